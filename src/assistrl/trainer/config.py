"""What the algorithms' configs share: validation messages, dict round trips."""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, fields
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
    def check_types(cls, d: Any, label: str) -> None:
        """Refuse a table that is not a dict, unknown keys, and values of the wrong type, by name.

        The type wanted is the field's default's: a bool field takes only true/false (so the string
        ``"False"`` from a mistyped ``--set`` is not silently truthy), a float field any real number,
        an int field an integer, a str field a string, ``hidden_sizes`` a list of positive integers.
        """
        if not isinstance(d, dict):
            raise ValueError(f"{label} = {d!r} is not allowed: must be a table of {label} options")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ValueError(f"unknown {label} option(s) {unknown}; allowed: {sorted(known)}")
        for name, value in d.items():
            f = known[name]
            default = f.default if f.default is not MISSING else None
            if default is None:
                continue
            if name == "hidden_sizes":
                ok = isinstance(value, (list, tuple)) and len(value) >= 1 and all(
                    isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in value)
                want = "a list of one or more positive integers, e.g. [64, 64]"
            elif isinstance(default, bool):
                ok, want = isinstance(value, bool), "true or false"
            elif isinstance(default, int):
                ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
            elif isinstance(default, float):
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                want = "a finite number"
            elif isinstance(default, str):
                ok, want = isinstance(value, str), "a string"
            else:  # pragma: no cover - every field has one of the types above
                continue
            if not ok:
                raise ValueError(f"{label}.{name} = {value!r} is not allowed: must be {want}{_hint(value)}")

    @classmethod
    def from_dict(cls, d: dict[str, Any], label: str | None = None):
        """Build and validate from a dict (a spec file's table); unknown keys and wrong types are refused by name."""
        known = {f.name for f in fields(cls)}
        if label is None:
            label = (d.get("algo", "ddpg") if isinstance(d, dict) else "ddpg") if "algo" in known else "ppo"
        cls.check_types(d, label)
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


def _hint(value: Any) -> str:
    """What to type instead, when a ``--set`` value was left a string because it is not TOML."""
    if not isinstance(value, str):
        return ""
    if value in ("True", "False", "TRUE", "FALSE"):
        return f" (TOML writes booleans in lower case: {value.lower()})"
    try:
        number = float(value)
    except ValueError:
        return ""
    return f" (TOML numbers need a digit before the point: write {number!r})"
