"""Scenarios by name: built-in scenario files, TOML paths and generator names.

The built-in scenarios are entry points of the group ``swarm_env.scenarios``, each naming a
TOML file shipped in a package (``thesis = "swarm_env.scenarios:thesis.toml"``), so another
package adds its own with one file and one line. :func:`load_scenario` reads any of them, a
path, or a generator name (:mod:`swarm_env.scenario.names`).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from importlib.metadata import EntryPoint
from pathlib import Path

from swarm_env.plugins import Plugins
from swarm_env.scenario.model import Scenario, scenario_from_dict
from swarm_env.scenario.names import generate, generator_names, generator_of


def _resource(point: EntryPoint) -> Path | None:
    """The file ``attr`` of the package ``module`` that an entry point ``"module:file.toml"`` names."""
    if not point.attr:
        return None
    try:
        return Path(str(resources.files(point.module).joinpath(point.attr)))
    except TypeError:  # the module is not a package: it holds no files
        return None


def _a_file(path: Path | None) -> Path | None:
    return path if path is not None and path.is_file() else None


SCENARIOS: Plugins[Path] = Plugins(
    "swarm_env.scenarios",
    "scenario",
    "built-in scenario",
    _a_file,
    "a scenario file ('package:file.toml')",
    resolve=_resource,
)


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios, sorted (load them by name)."""
    return SCENARIOS.names()


def load_scenario(name_or_path: str | Path | Scenario) -> Scenario:
    """Load a scenario by built-in name, by path, or by generator name.

    Args:
        name_or_path: a built-in name (``"thesis"``), a path to a TOML file, a generator
            name ``"random:N=6,obstacles=3,seed=4"`` (keys of
            :func:`~swarm_env.scenario.random_scenario`) or ``"thesis_like:seed=7"`` (keys
            ``seed``, ``obstacles``, ``radius``, ``offset`` of
            :func:`~swarm_env.scenario.thesis_like_scenario`), or a :class:`Scenario`
            (returned as is). A generator name with a range (``seed=0..99``) names many
            scenarios: expand it with :func:`~swarm_env.scenario.expand_scenarios`.

    Raises:
        ValueError: unknown name, a directory, unreadable TOML or any invalid field.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    text = str(name_or_path)
    if generator_of(text) is not None:
        return generate(text)
    path = _scenario_path(text)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: invalid TOML: {err}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"scenario {text!r}: cannot read {path}: {err}") from None
    return scenario_from_dict(raw, source=str(path))


def _scenario_path(text: str) -> Path:
    """The TOML file a scenario name or path stands for; a built-in name wins over a folder."""
    generators = " or ".join(f"'{name}:...'" for name in generator_names())
    choices = f"a built-in name ({', '.join(builtin_scenarios())}), a TOML file or a {generators} generator name"
    if not text.strip():
        raise ValueError(f"scenario {text!r}: empty name; expected {choices}")
    path = Path(text)
    if path.is_file():
        return path
    if not path.suffix and text in SCENARIOS:
        return SCENARIOS.load(text)
    if path.is_dir():
        raise ValueError(f"scenario {text!r}: {path} is a directory; expected {choices}")
    if not path.suffix:
        raise ValueError(
            f"scenario {text!r}: not a built-in name, not a file, and not a generator name; expected {choices}"
        )
    raise ValueError(f"scenario {text!r}: file not found")
