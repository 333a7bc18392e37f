"""Where a population's tensors live: the ``device`` of a spec, resolved, and the moves to and from it.

A spec names its device as ``cpu`` (the default), ``cuda``, ``cuda:N`` or ``auto`` (``cuda`` when
``torch.cuda.is_available()``, else ``cpu``, as Stable-Baselines3's ``device="auto"``).
:func:`check_device_name` checks the name alone (what a spec file may hold, on any machine);
:func:`resolve_device` turns it into a ``torch.device`` and refuses, in one line, a GPU this machine
does not have.

The trainer keeps three rules, so that the numbers on CPU are those of a trainer that knows no device
and a checkpoint opens anywhere:

* numpy arrays become tensors with :func:`from_numpy`: on CPU a view of the array's memory (no copy,
  as ``torch.from_numpy``), on another device a copy there;
* tensors go back to numpy with :func:`to_numpy` (``.numpy()`` on CPU, ``.cpu().numpy()`` elsewhere);
* everything that leaves a population (``state_dict``, a member's state for PBT's exploit, which
  crosses processes and machines in the sharded executors) is a CPU copy (:func:`cpu_copy`), and
  everything that comes in is copied onto the population's device, whatever device it is on.

Random numbers are drawn on CPU whatever the device (``rng.py``) and moved, so a member's numbers do
not depend on a GPU's random number generator.
"""

from __future__ import annotations

import re

import numpy as np
import torch

__all__ = ["DEVICE_HELP", "check_device_name", "cpu_copy", "from_numpy", "resolve_device", "to_numpy"]

#: what a device name may be, as messages say it
DEVICE_HELP = "must be cpu, cuda, cuda:N (N a GPU index) or auto"
_NAME = re.compile(r"cpu|auto|cuda(:\d+)?")


def check_device_name(value: object, field: str = "device") -> str:
    """``value`` if it is a device name a spec may hold (``cpu``, ``cuda``, ``cuda:N``, ``auto``), else
    ValueError naming it. Nothing about this machine is checked (see :func:`resolve_device`).

    >>> check_device_name("cuda:1")
    'cuda:1'
    >>> check_device_name("gpu")
    Traceback (most recent call last):
    ...
    ValueError: device = 'gpu' is not allowed: must be cpu, cuda, cuda:N (N a GPU index) or auto
    """
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise ValueError(f"{field} = {value!r} is not allowed: {DEVICE_HELP}")
    return value


def resolve_device(value: str | torch.device, field: str = "device") -> torch.device:
    """The ``torch.device`` that device name ``value`` stands for on this machine.

    ``auto`` is ``cuda`` when ``torch.cuda.is_available()``, else ``cpu``. ``cuda`` or ``cuda:N`` on a
    machine without a usable GPU (or without GPU ``N``) is a ValueError of one line saying so. Only
    ``torch.cuda.is_available()`` and ``torch.cuda.device_count()`` are asked, which do not create a
    CUDA context.

    >>> resolve_device("cpu")
    device(type='cpu')
    """
    if isinstance(value, torch.device):
        value = str(value)
    name = check_device_name(value, field)
    if name == "cpu":
        return torch.device("cpu")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        raise ValueError(f"{field} = {name!r} is not allowed here: torch.cuda.is_available() is False (this torch "
                         f"build: {torch.__version__}); use cpu or auto")
    device = torch.device(name)
    count = torch.cuda.device_count()
    if device.index is not None and device.index >= count:
        raise ValueError(f"{field} = {name!r} is not allowed here: this machine has {count} GPU(s), cuda:0 to "
                         f"cuda:{count - 1}; use one of them, cuda, cpu or auto")
    return device


def from_numpy(x: np.ndarray, device: torch.device) -> torch.Tensor:
    """``x`` as a tensor on ``device``: on CPU a view of ``x``'s memory (``torch.from_numpy``), elsewhere
    a copy on ``device``."""
    t = torch.from_numpy(x)
    return t if device.type == "cpu" else t.to(device)


def to_numpy(t: torch.Tensor) -> np.ndarray:
    """``t`` as a numpy array: a view of its memory on CPU (``.numpy()``), a copy from any other device."""
    return t.numpy() if t.device.type == "cpu" else t.cpu().numpy()


def cpu_copy(t: torch.Tensor) -> torch.Tensor:
    """A copy of ``t`` on CPU, detached (``.clone()`` on CPU: never a view of the live tensor)."""
    t = t.detach()
    return t.clone() if t.device.type == "cpu" else t.cpu()
