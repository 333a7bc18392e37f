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

Precision: an off-policy update may run its matrix products in bfloat16 (``td3.precision = "bf16"``,
:func:`update_autocast`), with the weights, the optimiser's state, the targets and the losses kept in
float32. It is allowed only where the hardware multiplies bf16 natively (:func:`check_precision`): on a
CPU with the ``avx512_bf16`` or ``amx_bf16`` instructions (x86) or the ``bf16`` extension (Arm), read
from Linux's ``/proc/cpuinfo``, and on a CUDA GPU for which ``torch.cuda.is_bf16_supported()`` holds.
Elsewhere torch would emulate bf16 in software, slower than float32, so the option is refused in one
line that names what is missing rather than run slower in silence.
"""

from __future__ import annotations

import contextlib
import re

import numpy as np
import torch

__all__ = ["DEVICE_HELP", "PRECISIONS", "check_device_name", "check_precision", "cpu_bf16_missing", "cpu_copy",
           "from_numpy", "resolve_device", "to_numpy", "update_autocast"]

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


#: the precisions an off-policy update's matrix products may run in (``OffPolicyConfig.precision``)
PRECISIONS = ("fp32", "bf16")

#: the CPU flags (``/proc/cpuinfo``) of native bf16 dot products: x86's AVX-512 BF16 and AMX, Arm's BF16
_BF16_FLAGS = ("avx512_bf16", "amx_bf16", "bf16")


def cpu_bf16_missing(cpuinfo: str = "/proc/cpuinfo") -> str | None:
    """None when this CPU multiplies bf16 natively, else what is missing, as a clause of a message.

    Reads the ``flags`` (x86) or ``Features`` (Arm) lines of Linux's ``cpuinfo``; on a system without that
    file nothing can be told, which counts as missing (the message says so).
    """
    try:
        with open(cpuinfo, encoding="utf-8", errors="replace") as fh:
            text = fh.read()
    except OSError:
        return f"this CPU's instructions cannot be read ({cpuinfo} is not there; only Linux's is read)"
    flags: set[str] = set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip().lower() in ("flags", "features"):
            flags.update(value.split())
    if any(f in flags for f in _BF16_FLAGS):
        return None
    return ("this CPU has no bf16 dot-product instructions (none of " + ", ".join(_BF16_FLAGS[:2])
            + f" or Arm's bf16 among the flags of {cpuinfo}), so torch would emulate bf16, slower than fp32")


def check_precision(precision: str, device: str | torch.device, field: str = "precision") -> None:
    """Refuse, in one line, a precision that is not one of :data:`PRECISIONS`, or ``"bf16"`` on a device
    without native bf16 products (see the module's docstring). ``device`` is a name or a ``torch.device``.

    >>> check_precision("fp32", "cpu")
    >>> check_precision("fp16", "cpu")
    Traceback (most recent call last):
    ...
    ValueError: precision = 'fp16' is not allowed: must be "fp32" or "bf16"
    """
    if precision not in PRECISIONS:
        raise ValueError(f"{field} = {precision!r} is not allowed: must be \"fp32\" or \"bf16\"")
    if precision == "fp32":
        return
    dev = resolve_device(device) if not isinstance(device, torch.device) else device
    if dev.type == "cuda":
        if not torch.cuda.is_bf16_supported():
            raise ValueError(f"{field} = 'bf16' is not allowed on {dev}: torch.cuda.is_bf16_supported() is False "
                             "for this GPU; use \"fp32\"")
        return
    missing = cpu_bf16_missing()
    if missing is not None:
        raise ValueError(f"{field} = 'bf16' is not allowed on this machine: {missing}; use \"fp32\"")


def update_autocast(precision: str, device: torch.device):
    """The context an update's forward passes run in: ``torch.autocast`` to bfloat16 for ``"bf16"``
    (matrix products in bf16 with float32 accumulation; everything else, the weights and the losses in
    float32), nothing for ``"fp32"``."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()
