"""Controllers by name, found through package entry points (SPEC sections 5 and 7).

Every controller, ours included, is an entry point of the group ``swarm_env.controllers``
(``name = "module:Class"``) declared in its package's ``pyproject.toml``. The names are read
from the installed metadata without importing anything; a class is imported only when its
name is used. A controller whose class sets :attr:`~swarm_env.evaluation.controller.Controller.argument`
takes a value after a colon (``ppo:PATH``), passed to its constructor under that keyword.
"""

from __future__ import annotations

from functools import cache
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any

from swarm_env.evaluation.controller import Controller
from swarm_env.scenario import Scenario

GROUP = "swarm_env.controllers"
#: Wrappers around any controller (``swarm-eval --shield`` wraps with the entry point ``shield``).
WRAPPER_GROUP = "swarm_env.wrappers"

#: Extras to name when a controller's module cannot be imported (its package is installed
#: without the optional dependencies it needs).
_INSTALL_HINTS = {"train": "pip install -e '.[rl]' (torch's CPU wheel first: pip install torch==2.13.0)"}


@cache
def _entry_points(group: str = GROUP) -> dict[str, EntryPoint]:
    found = {}
    for ep in sorted(entry_points(group=group), key=lambda ep: ep.name):
        found.setdefault(ep.name, ep)
    return found


def controller_names() -> list[str]:
    """Every registered controller name, sorted (no module is imported)."""
    return list(_entry_points())


def settings_sections() -> list[str]:
    """Names a scenario's ``[controllers.NAME]`` table may carry: every controller and wrapper."""
    return sorted({*_entry_points(), *_entry_points(WRAPPER_GROUP)})


def split_name(spec: str) -> tuple[str, str | None]:
    """``"ppo:run/model.zip"`` -> ``("ppo", "run/model.zip")``; ``"nominal"`` -> ``("nominal", None)``."""
    name, colon, argument = spec.partition(":")
    return name.strip(), (argument if colon else None)


def controller_class(spec: str) -> type[Controller]:
    """The class registered under the name of ``spec`` (its argument, if any, is ignored).

    Raises:
        ValueError: an unknown name (listing the registered ones), or a module that cannot be
            imported (naming the missing package and how to install it).
    """
    name, _ = split_name(spec)
    points = _entry_points()
    if name not in points:
        raise ValueError(f"controller: unknown controller {name!r}; expected one of {controller_names()} or 'all'")
    return _load(points, name)


def wrap(controller: Controller, name: str, **settings: Any) -> Controller:
    """``controller`` behind the wrapper registered as ``name`` (group ``swarm_env.wrappers``).

    Raises:
        ValueError: an unknown wrapper, or one whose module cannot be imported.
    """
    points = _entry_points(WRAPPER_GROUP)
    if name not in points:
        raise ValueError(f"wrapper: unknown wrapper {name!r}; expected one of {sorted(points)}")
    return _load(points, name)(controller, **settings)


def _load(points: dict[str, EntryPoint], name: str) -> type[Controller]:
    try:
        cls = points[name].load()
    except ModuleNotFoundError as err:
        package = points[name].module.partition(".")[0]
        hint = _INSTALL_HINTS.get(package, f"install the package that provides {points[name].value}")
        raise ValueError(f"controller: {name!r} needs {err.name!r}, which is not installed; {hint}") from None
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"controller: entry point {name!r} = {points[name].value!r} is not a Controller subclass")
    return cls


def make_controller(spec: str, scenario: Scenario | str | Path, **settings: Any) -> Controller:
    """Build the controller named by ``spec`` (``"nominal"``, ``"ppo:PATH"``, ...) for ``scenario``.

    Raises:
        ValueError: an unknown name, a missing or unexpected ``:ARGUMENT``, or an invalid setting.
    """
    name, argument = split_name(spec)
    cls = controller_class(name)
    if cls.argument is None:
        if argument is not None:
            raise ValueError(f"controller: {name!r} takes no argument, got {spec!r}")
        return cls(scenario, **settings)
    if not argument:
        raise ValueError(f"controller: {name!r} needs its {cls.argument}, as '{name}:{cls.argument.upper()}'")
    return cls(scenario, **{cls.argument: argument}, **settings)
