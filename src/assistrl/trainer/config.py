"""What the algorithms' configs share: a typed spec part with its cross-field checks and dict round trips."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Self

from pydantic import BeforeValidator, Field, model_validator

from ..validation import SpecModel

__all__ = ["AlgoConfig", "HiddenSizes", "network_parameters"]


def _as_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


#: hidden layer widths: one or more positive integers (a list in TOML and JSON)
HiddenSizes = Annotated[tuple[Annotated[int, Field(ge=1)], ...], BeforeValidator(_as_tuple), Field(min_length=1)]


class AlgoConfig(SpecModel):
    """Base of the algorithms' configs (``PPOConfig``, ``OffPolicyConfig``): a :class:`SpecModel` whose
    field types and simple bounds are declared on the fields, and whose rules between fields (a
    multiple of ``num_envs``, ...) are :meth:`_check`."""

    def _name(self) -> str:
        """The prefix of this config's fields in messages and spec files (``ppo``, ``ddpg``, ``td3``)."""
        return self._label

    def _need(self, cond: bool, field: str, allowed: str) -> None:
        if not cond:
            raise ValueError(f"{self._name()}.{field} = {getattr(self, field)!r} is not allowed: must be {allowed}")

    def _check(self) -> None:
        """Rules between fields; raise ``ValueError`` through :meth:`_need`."""

    @model_validator(mode="after")
    def _rules(self):
        self._check()
        return self

    def resolved(self, env_id: str, env_kwargs: Mapping[str, Any]) -> Self:
        """These options for a run in ``env_id`` with ``env_kwargs``, every option whose default depends on
        the environment set to the value the run uses (what config.json records); they are themselves
        when none does (a subclass with such an option overrides it)."""
        return self

    def to_dict(self) -> dict[str, Any]:
        d = self.model_dump()
        d["hidden_sizes"] = list(self.hidden_sizes)  # type: ignore[attr-defined]  # a field of every algorithm's config
        return d



def network_parameters(obs_dim: int, hidden: tuple[int, ...] | list[int], act_dim: int) -> int:
    """Parameters of one member's actor and critic pair as the memory estimates count them: an MLP of
    ``hidden`` widths from the observation, with heads of ``act_dim`` and 1 outputs.

    >>> network_parameters(8, (64, 64), 4)
    5061
    """
    sizes = [int(obs_dim), *[int(h) for h in hidden]]
    return sum(a * b + b for a, b in zip(sizes, sizes[1:])) + sizes[-1] * (act_dim + 1) + act_dim + 1
