"""Controllers by name, found through package entry points (SPEC sections 5 and 7).

Every controller, ours included, is an entry point of the group ``swarm_env.controllers``
(``name = "module:Class"``) declared in its package's ``pyproject.toml``; wrappers around any
controller are entry points of ``swarm_env.wrappers``. The names are read from the installed
metadata without importing anything; a class is imported only when its name is used
(:class:`swarm_env.plugins.Plugins`). A controller whose class sets
:attr:`~swarm_env.evaluation.controller.Controller.argument` takes a value after a colon
(``ppo:PATH``), passed to its constructor under that keyword.

A scenario's ``[controllers.NAME]`` tables are checked here, where controllers are built:
each name must be a registered controller or wrapper.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from swarm_env.evaluation.controller import Controller
from swarm_env.plugins import Plugins, subclass_of
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_table, errors_from

GROUP = "swarm_env.controllers"
#: Wrappers around any controller (``swarm-eval --shield`` wraps with the entry point ``shield``).
WRAPPER_GROUP = "swarm_env.wrappers"

#: Extras to name when a controller's module cannot be imported (its package is installed
#: without the optional dependencies it needs).
_INSTALL_HINTS = {"train": "pip install -e '.[rl]' (torch's CPU wheel first: pip install torch==2.13.0)"}

CONTROLLERS: Plugins[type[Controller]] = Plugins(
    GROUP, "controller", "controller", subclass_of(Controller), "a Controller subclass", hints=_INSTALL_HINTS
)
WRAPPERS: Plugins[type[Controller]] = Plugins(
    WRAPPER_GROUP, "wrapper", "wrapper", subclass_of(Controller), "a Controller subclass", hints=_INSTALL_HINTS
)


def controller_names() -> list[str]:
    """Every registered controller name, sorted (no module is imported)."""
    return CONTROLLERS.names()


def settings_sections() -> list[str]:
    """Names a scenario's ``[controllers.NAME]`` table may carry: every controller and wrapper."""
    return sorted({*CONTROLLERS.names(), *WRAPPERS.names()})


def check_settings_sections(scenario: Scenario) -> None:
    """Every ``[controllers.NAME]`` table of ``scenario`` names a registered controller or wrapper.

    Raises:
        ValueError: ``"<source>: controllers.NAME: unknown key; allowed keys are [...]"``.
    """
    with errors_from(scenario.source):
        check_table("controllers", scenario.controllers, settings_sections())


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
    if name not in CONTROLLERS:
        raise ValueError(f"controller: unknown controller {name!r}; expected one of {controller_names()} or 'all'")
    return CONTROLLERS.load(name)


def wrapper_names() -> list[str]:
    """Every registered wrapper name, sorted (no module is imported)."""
    return WRAPPERS.names()


def wrapper_class(name: str) -> type[Controller]:
    """The class registered as wrapper ``name``; its ``settings_class`` gives the ``--<name>-<setting>`` flags.

    Raises:
        ValueError: an unknown wrapper (listing the registered ones) or one whose module cannot be imported.
    """
    return WRAPPERS.load(name)


def wrap(controller: Controller, name: str, **settings: Any) -> Controller:
    """``controller`` behind the wrapper registered as ``name`` (group ``swarm_env.wrappers``).

    Args:
        controller: the controller to wrap.
        name: the wrapper's registered name.
        **settings: the wrapper's own settings (``swarm-eval --shield-horizon 3``: ``horizon=3``),
            over the scenario's ``[controllers.<name>]``.

    Raises:
        ValueError: an unknown wrapper, one whose module cannot be imported, an invalid setting,
            or a ``[controllers.*]`` table of the scenario that names no controller or wrapper.
    """
    check_settings_sections(controller.scenario)
    return wrapper_class(name)(controller, **settings)


def make_controller(spec: str, scenario: Scenario | str | Path, **settings: Any) -> Controller:
    """Build the controller named by ``spec`` (``"nominal"``, ``"ppo:PATH"``, ...) for ``scenario``.

    Raises:
        ValueError: an unknown name, a missing or unexpected ``:ARGUMENT``, a
            ``[controllers.*]`` table of the scenario that names no controller or wrapper, or
            an invalid setting.
    """
    name, argument = split_name(spec)
    cls = controller_class(name)
    scenario = load_scenario(scenario)
    check_settings_sections(scenario)
    if cls.argument is None:
        if argument is not None:
            raise ValueError(f"controller: {name!r} takes no argument, got {spec!r}")
        return cls(scenario, **settings)
    if not argument:
        raise ValueError(f"controller: {name!r} needs its {cls.argument}, as '{name}:{cls.argument.upper()}'")
    return cls(scenario, **{cls.argument: argument}, **settings)
