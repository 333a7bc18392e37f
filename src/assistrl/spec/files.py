"""A spec from a file: a TOML spec read with overrides on top (:func:`load_config`,
:func:`read_config_file`) and the rule that merges two spec tables (:func:`merge_overrides`)."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from .config import ExperimentConfig

__all__ = ["load_config", "merge_overrides", "read_config_file"]


def load_config(path: str | os.PathLike[str], overrides: dict[str, Any] | None = None) -> ExperimentConfig:
    """Read a TOML spec (top-level keys are :class:`~assistrl.spec.config.ExperimentConfig` fields and schedule options;
    ``[pbt]`` and ``[ppo]`` tables), apply ``overrides`` on top, and validate."""
    merged = merge_overrides(read_config_file(path), overrides or {})
    return ExperimentConfig.from_dict(merged, source=str(path))


def read_config_file(path: str | os.PathLike[str], what: str = "config file") -> dict[str, Any]:
    """The raw table of a TOML spec file (not validated); ``what`` names the file in errors."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {str(path)!r} is a folder, not a TOML file")
    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (TOML must be UTF-8 text)") from None


def merge_overrides(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` on top, tables merged key by key (neither is changed).

    >>> merge_overrides({"iterations": 60, "ppo": {"learning_rate": 3e-4, "num_envs": 8}}, {"ppo": {"num_envs": 2}})
    {'iterations': 60, 'ppo': {'learning_rate': 0.0003, 'num_envs': 2}}
    """
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge_overrides(out[k], v)
        else:
            out[k] = v
    return out
