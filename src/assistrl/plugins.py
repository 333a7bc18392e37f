"""Extensions found in every process a run uses: plugin modules and the entry points that name them.

An extension (an algorithm, a schedule, an assisted environment) registers itself when its module is
imported (:func:`assistrl.register_algorithm`, :func:`assistrl.spec.config.register_schedule`,
:func:`assistrl.register_assist`). Two routes bring such a module into a process:

* **Entry points.** A package that declares, in its ``pyproject.toml``,

  .. code-block:: toml

      [project.entry-points."assistrl.plugins"]
      my_extension = "my_package.assistrl_plugin"

  is imported by :func:`load_entry_points`, which ``import assistrl`` calls once: every process that
  imports assistrl (a fresh shell, a spawn shard, a Ray actor) then has its extensions, as Gymnasium
  and pytest find theirs. A plugin that fails to import (whatever it raises, ``sys.exit`` included) is
  named in a one-line warning and left out; the rest of assistrl still works. (An entry point may also
  name a function, ``"pkg.mod:register"``: it is called once after the import.)
* **Modules by name.** ``assistrl train --import MODULE`` (repeatable) or ``assistrl.train(...,
  plugins=["MODULE"])`` imports a module that is importable (on ``sys.path`` or ``PYTHONPATH``) but not
  installed as a package.

Either way the spec's ``plugins`` field, which ``config.json`` keeps, lists the modules a run used:
those named and those that define the run's algorithm, schedule or assisted environment when they
are not the package's own (:func:`extension_modules`). ``assistrl.load``, ``render``, ``train
--resume``, ``report``, ``plot``, spawn shards and Ray actors import them again before they read the
spec, or refuse in one line naming the plugin that is missing or fails (whatever it raises, ``sys.exit``
included). An extension defined in a script (module
``__main__``) cannot be imported by another process: move it into a module of its own.

What a plugin is trusted with: importing it runs its code with the user's rights, as importing any
package does. ``config.json`` names modules, never paths; a run folder from someone else names the
modules it will import, and only installed or ``PYTHONPATH`` modules can be.
"""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Iterable
from typing import Any

__all__ = ["ENTRY_POINT_GROUP", "PluginMissing", "extension_modules", "import_plugins", "load_entry_points"]

#: the entry-point group a package declares its assistrl plugins in
ENTRY_POINT_GROUP = "assistrl.plugins"

_ENTRY_POINTS_LOADED = False


class PluginMissing(ValueError):
    """A plugin module a spec names cannot be imported, or failed while imported (the message is one line)."""


def _check_name(name: Any) -> str:
    if not isinstance(name, str) or not name or not all(part.isidentifier() for part in name.split(".")):
        raise PluginMissing(f"plugin {name!r} is not allowed: must be a module name such as 'my_package.plugin'")
    return name


def import_plugins(names: Iterable[Any], where: str = "the spec") -> list[str]:
    """Import each module of ``names`` (once per process), so that what it registers is registered here;
    the names, checked. A module that cannot be imported, or whose code raises anything while it is
    imported (an exception, ``sys.exit``), is refused in one line naming it and ``where`` it was named
    (:class:`PluginMissing`)."""
    out = []
    for name in names:
        name = _check_name(name)
        if name not in sys.modules:
            try:
                importlib.import_module(name)
            except ModuleNotFoundError as exc:
                raise PluginMissing(f"plugin {name!r}, named by {where}, cannot be imported ({exc}); install the "
                                    "package that provides it, or put it on PYTHONPATH") from None
            except (Exception, SystemExit) as exc:  # its own code failed: whatever it raised, one line
                raise PluginMissing(f"plugin {name!r}, named by {where}, cannot be imported: importing it raised "
                                    f"{failure(exc)}; fix the plugin") from None
        out.append(name)
    return out


def failure(exc: BaseException) -> str:
    """What a plugin raised, on one line: ``RuntimeError: message``, ``SyntaxError: ... (file, line N)``,
    ``SystemExit(3)`` (a plugin that calls ``sys.exit``)."""
    if isinstance(exc, SystemExit):
        return f"SystemExit({exc.code!r}) (it called sys.exit)"
    text = " ".join(str(exc).split()) or "(no message)"
    return f"{type(exc).__name__}: {text}"


def load_entry_points() -> list[str]:
    """Import every plugin of the entry-point group :data:`ENTRY_POINT_GROUP` (once per process); the
    names of those that loaded. One that fails is named in a warning and skipped."""
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return []
    _ENTRY_POINTS_LOADED = True
    from importlib.metadata import entry_points

    loaded = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            target = ep.load()
            if callable(target) and ":" in ep.value:
                target()
        except (Exception, SystemExit) as exc:  # a broken plugin must not break (or end) assistrl itself
            # one line: a warning of no source file prints no source line under its location
            warnings.warn_explicit(f"assistrl plugin {ep.name!r} ({ep.value}) failed to load and is left out: "
                                   f"{failure(exc)}", RuntimeWarning, filename="assistrl", lineno=0,
                                   module="assistrl.plugins")
            continue
        loaded.append(ep.name)
    return loaded


def _module_of(obj: Any) -> str | None:
    """The module that defines ``obj`` (a class, a function, or a ``"module:attr"`` import path)."""
    if isinstance(obj, str):
        return obj.partition(":")[0] or None
    return getattr(obj, "__module__", None)


def extension_modules(algo: Any = None, schedule: Any = None, assist: Any = None) -> list[str]:
    """The modules, not the package's own and not ``__main__``, that define the given algorithm
    descriptor's classes, the schedule options class and the assist factory: what a run using them
    records in ``plugins`` so that another process can import them."""
    found: list[str] = []
    objs = [] if algo is None else [algo.config, algo.population]
    for obj in [*objs, schedule, assist]:
        mod = None if obj is None else _module_of(obj)
        if mod and mod != "__main__" and mod.split(".")[0] != "assistrl" and mod not in found:
            found.append(mod)
    return found
