"""A run's ``checkpoint.pt`` and ``final_repeat{r}.pt``: tensors and plain containers only, written to a
temporary name and renamed into place, and loaded with ``torch.load(..., weights_only=True)``."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from .atomic import atomic_write_bytes

__all__ = ["load_checkpoint", "save_checkpoint"]


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` (tensors and plain containers) to ``path`` with ``torch.save``, atomically. A
    population's ``state_dict`` holds CPU tensors whatever its device, so the file opens anywhere."""
    import torch

    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


def load_checkpoint(path: Path, map_location: Any = "cpu") -> dict[str, Any]:
    """A checkpoint written by :func:`save_checkpoint` (``torch.load(..., weights_only=True)``); a
    damaged file is a ValueError naming it.

    :param map_location: where its tensors are put (``torch.load``'s ``map_location``). The default,
        CPU, opens a checkpoint on any machine, whatever device wrote it; a population copies its part
        onto its own device in ``load_state_dict``, and the sharded executors send CPU tensors to their
        shards.
    """
    import torch

    try:
        state = torch.load(path, weights_only=True, map_location=map_location)
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for a damaged file
        first_line = str(exc).splitlines()[0] if str(exc) else "empty"
        raise ValueError(f"{path} cannot be read ({type(exc).__name__}: {first_line}): "
                         "the file is damaged (truncated, empty or not a checkpoint), so the iterations it held cannot "
                         "be recovered; move it away, then resume with --restart to start over") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path} is not an assistrl checkpoint (it holds a {type(state).__name__})")
    return state
