"""What the algorithms' configs share: validation messages, dict round trips."""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any

__all__ = ["AlgoConfig"]


class AlgoConfig:
    """Mixin for the algorithms' dataclass configs (``PPOConfig``, ``OffPolicyConfig``)."""

    def _label(self) -> str:
        """The prefix of this config's fields in messages and spec files (``ppo``, ``ddpg``, ``td3``)."""
        raise NotImplementedError

    def _need(self, cond: bool, field: str, allowed: str) -> None:
        if not cond:
            raise ValueError(f"{self._label()}.{field} = {getattr(self, field)!r} is not allowed: must be {allowed}")

    def validate(self) -> None:
        raise NotImplementedError

    @classmethod
    def from_dict(cls, d: dict[str, Any]):
        """Build and validate from a dict (a spec file's table); unknown keys are refused by name."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            label = d.get("algo", "ppo") if "algo" in known else "PPO"
            raise ValueError(f"unknown {label} option(s) {unknown}; allowed: {sorted(known)}")
        d = dict(d)
        if "hidden_sizes" in d:
            d["hidden_sizes"] = tuple(int(h) for h in d["hidden_sizes"])
        cfg = cls(**d)
        cfg.validate()
        return cfg

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d
