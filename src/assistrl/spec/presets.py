"""The preset files this version ships (``assistrl/presets/NAME.toml``): whether one exists, and its table.

:mod:`assistrl.reproduce` runs them; the plots (:mod:`assistrl.analysis.plots`) take a preset's ``title``
for a figure without a caption of its own. Nothing here imports the rest of the package.
"""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from typing import Any

__all__ = ["has_preset", "read_preset"]

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def _resource(name: str) -> Any:
    return resources.files("assistrl.presets").joinpath(f"{name}.toml")


def has_preset(name: str) -> bool:
    """Whether ``name`` (``fig1``, ``her-pick``) has a preset file in this version.

    >>> has_preset("fig1"), has_preset("no-such-figure"), has_preset("../reproduce")
    (True, False, False)
    """
    return bool(_NAME.fullmatch(name)) and ".." not in name and _resource(name).is_file()


def read_preset(name: str) -> dict[str, Any] | None:
    """The table of the shipped preset ``name``, or ``None`` if this version has none of that name.

    >>> read_preset("fig1")["figure"], read_preset("no-such-figure")
    ('fig1', None)
    """
    return tomllib.loads(_resource(name).read_text()) if has_preset(name) else None
