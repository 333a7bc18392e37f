"""The run folder's two JSON files: ``config.json``, the resolved spec the run trains (its writer and its
checked reader), and ``backend.json``, which executor trained it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from .atomic import atomic_write_text
from .folder import BACKEND_FILE, CONFIG_FILE

__all__ = ["read_backend", "read_run_config", "write_backend", "write_run_config"]


def write_run_config(out: Path, config: dict[str, Any]) -> None:
    """Write ``config`` (a resolved spec, ``ExperimentConfig.to_dict()``) as run folder ``out``'s ``config.json``."""
    atomic_write_text(Path(out) / CONFIG_FILE, json.dumps(config, indent=2) + "\n")


def write_backend(out: Path, info: dict[str, Any]) -> None:
    """Write ``backend.json``: which executor ran the run (``{"backend": ..., "parts": [...]}``)."""
    atomic_write_text(Path(out) / BACKEND_FILE, json.dumps(info, indent=2) + "\n")


def read_backend(out: str | os.PathLike[str]) -> dict[str, Any]:
    """The content of run folder ``out``'s ``backend.json``; ``{"backend": "local"}`` when it has none (a
    run folder from before the file existed, or written by a local run of an older version).

    :raises ValueError: the file is not a JSON object naming a backend
    """
    path = Path(out) / BACKEND_FILE
    if not path.is_file():
        return {"backend": "local"}
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(info, dict) or not isinstance(info.get("backend"), str):
        raise ValueError(f"{path}: expected a JSON object with a \"backend\" name")
    return info


def read_run_config(path: str | os.PathLike[str], resuming: bool = False) -> dict[str, Any]:
    """The JSON object of a run folder's ``config.json``; ``path`` is the file or the run folder.

    A damaged file is a ValueError naming it; with ``resuming`` the message adds that the run cannot be
    resumed (what a damaged spec means to ``--resume``).
    """
    path = Path(path)
    if path.is_dir():
        path = path / CONFIG_FILE
    try:
        d = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        lost = "; the run's spec is lost, so it cannot be resumed" if resuming else ""
        raise ValueError(f"{path}: not valid JSON ({exc}){lost}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: expected a JSON object (the run's spec), got {type(d).__name__}")
    return d
