"""``assistrl train``'s flags, generated from the spec's fields and the registered schedules' options,
so a field is declared once (:func:`spec_flags`)."""

from __future__ import annotations

import types
import typing
from typing import Any, Literal

from ..schedules.pbt_config import PBTConfig
from . import config
from .config import ExperimentConfig, schedules_using

__all__ = ["Flag", "spec_flags"]


class Flag(typing.NamedTuple):
    """One ``assistrl train`` flag generated from a spec field."""

    flag: str
    path: tuple[str, ...]
    type: Any
    nargs: str | None
    help: str
    group: str


def _flag_type(annotation: Any) -> tuple[Any, str | None]:
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _flag_type(args[0])
    if origin in (typing.Union, types.UnionType) and len(args) == 1:
        return _flag_type(args[0])
    if origin in (list, tuple):
        inner = _flag_type(args[0])[0] if args else str
        return inner, "+"
    if origin is Literal:
        return str, None
    return (annotation if annotation in (int, float, str) else str), None


def spec_flags() -> list[Flag]:
    """The flags of ``assistrl train``, one per spec field (a field whose ``flag`` is None has none:
    tables and rarely set fields go through ``--set``), with the field's description as help."""
    out: list[Flag] = []

    def add(name: str, field: Any, path: tuple[str, ...], group: str, extra: str = "") -> None:
        meta = field.json_schema_extra or {}
        if "flag" in meta and meta["flag"] is None:
            return
        flag = meta.get("flag") or "--" + name.replace("_", "-")
        typ, nargs = _flag_type(field.annotation)
        choices = typing.get_args(field.annotation) if typing.get_origin(field.annotation) is Literal else ()
        text = (field.description or "") + (f": {' | '.join(choices)}" if choices else "") + extra
        out.append(Flag(flag, path, typ, nargs, text, group))

    for name, field in ExperimentConfig.model_fields.items():
        if name == "options":
            out.append(Flag("--schedule", ("schedule",), str, None,
                            " | ".join(config.SCHEDULES) + " (default pbt; each takes only its own options below)",
                            "spec"))
            seen: set[str] = set()
            for cls in config._OPTION_CLASSES.values():
                for key, f in cls.model_fields.items():
                    if key in ("schedule", "pbt", "adaptive") or key in seen:
                        continue
                    seen.add(key)
                    add(key, f, (key,), "spec", f" [{', '.join(schedules_using(key))}]")
            continue
        add(name, field, (name,), "spec")
    for name, field in PBTConfig.model_fields.items():
        add(name, field, ("pbt", name), "PBT (Ray Tune's names)")
    return out
