"""Where ``assistrl train`` runs an experiment.

``local``
    :func:`assistrl.experiment.run`: the whole population in one process (the default).
``ray``
    :func:`assistrl.backends.ray_tune.run_ray`: one Ray Tune trial per member, scheduled by Ray Tune's
    population based training, on this machine or on a Ray cluster (``pip install 'assistrl[ray]'``).

Both write the same run folder (``config.json``, ``results.csv``, ``lineage.csv``, ``checkpoint.pt``,
``final_repeat{r}.pt``), so ``assistrl plot``, ``report``, ``render`` and ``train --resume`` read either.
A Ray run folder also holds ``backend.json`` (which backend and scheduler made it; ``config.json``
stays a plain :class:`~assistrl.experiment.ExperimentConfig`) and ``ray/``, Ray Tune's own
experiment folders.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

#: the file in a run folder that names the backend that made it (absent: local); see assistrl.runfolder
from ..runfolder import BACKEND_FILE

__all__ = ["BACKENDS", "BACKEND_FILE", "BackendUnavailable", "backend_of"]

#: the backends ``assistrl train --backend`` accepts
BACKENDS = ("local", "ray")


class BackendUnavailable(RuntimeError):
    """A backend (or a scheduler of it) needs packages that are not installed; the message says which."""


def backend_of(run_dir: str | os.PathLike) -> dict:
    """What made the run folder ``run_dir``: the content of its ``backend.json``, or ``{"backend": "local"}``.

    :param run_dir: a run folder
    :raises ValueError: ``backend.json`` exists but is not a JSON object naming a known backend
    """
    path = Path(run_dir) / BACKEND_FILE
    if not path.is_file():
        return {"backend": "local"}
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(info, dict) or info.get("backend") not in BACKENDS:
        raise ValueError(f"{path}: expected a JSON object with \"backend\" one of {list(BACKENDS)}")
    return info
