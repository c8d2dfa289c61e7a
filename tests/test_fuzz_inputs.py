"""Bad input, fuzzed: every malformed value a user can hand the package ends in one line naming its field.

Property tests (hypothesis, derandomized so CI sees the same examples every run) over the five
doors of user input: scenario files (as TOML text and as tables), generator names
(``random:N=..``, ``thesis_like:..``), the env's keyword arguments, controller settings
(a scenario's ``[controllers.NAME]`` tables) and ``swarm-eval``'s command line. Each example
must either be accepted (and then work: the env resets and steps, the command exits 0) or be
refused with a ``ValueError`` (``SystemExit`` 1 or 2 on the command line) whose message is one
line naming the field. Any other exception, a traceback, or a message naming no field fails.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from contextlib import redirect_stderr, redirect_stdout
from io import StringIO
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from swarm_env.evaluation.cli import main as swarm_eval
from swarm_env.evaluation.registry import make_controller
from swarm_env.parking_v0 import parallel_env
from swarm_env.scenario import load_scenario, scenario_from_dict
from swarm_env.validation import key_name

#: Examples per property (the command line: CLI_EXAMPLES); the six take about 30-60 s together on one core.
EXAMPLES = 400
CLI_EXAMPLES = 200
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
THESIS = load_scenario("thesis")
THESIS_TOML = Path(THESIS.source).read_text()

# -- values ----------------------------------------------------------------------------------

#: Integers a user mistypes: signs, zero, the edges of 64 bits and far beyond, kept small where valid.
INTEGERS = st.one_of(
    st.integers(-3, 12), st.sampled_from([10**7, 10**9, 2**31, 2**63 - 1, 2**63, 10**30, -(2**63), -(10**30)])
)
FLOATS = st.one_of(
    st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e300, 1.7976931348623157e308, -1e300, math.nan, math.inf, -math.inf]),
    st.floats(-5, 5, allow_nan=False),
)
TEXT = st.one_of(
    st.sampled_from(["", " ", "é", "ünïcødé", "💥", "\u202e", "\x00", "nan", "1e400", "thesis", "none", "0x10"]),
    st.text(max_size=6),
)
SCALARS = st.one_of(INTEGERS, FLOATS, TEXT, st.booleans())
#: Any TOML value: scalars, (nested) arrays and tables, empty ones included.
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(TEXT, inner, max_size=3)),
    max_leaves=6,
)


def _one_line_naming(message: str, names: set[str], where: str | None = None) -> None:
    """``message`` is one line, and ``where`` (default: all of it) names one of ``names``."""
    event("refused")
    assert message and "\n" not in message and "Traceback" not in message, message
    where = message if where is None else where
    assert any(name in where for name in names), f"{message!r} names none of {sorted(names)}"


# -- scenario tables and files ---------------------------------------------------------------


def _render(path: tuple[Any, ...]) -> str:
    text = ""
    for part in path:
        name = key_name(part)  # how messages show a key that does not print as itself (a newline, "")
        text += f"[{part}]" if isinstance(part, int) else (f".{name}" if text else name)
    return text


def _names_for(path: tuple[Any, ...]) -> set[str]:
    """What a message about a change at ``path`` may name: the path or a prefix two deep, or a radius in words."""
    names = {_render(path[:k]) for k in range(min(len(path), 2), len(path) + 1)}
    container = path
    while container and isinstance(container[-1], int):  # an item of a list: the list's own check
        container = container[:-1]
    names.add(_render(container))
    if path[:2] == ("robot", "radius"):
        names.add("robot radius")  # the layout check: "distance < 2 x robot radius"
    if path[0] == "obstacles" and len(path) > 1:
        names.add(f"obstacles[{path[1]}]")  # "robots[i].start: ... is inside obstacles[j]"
    if path[0] == "robots" and len(path) > 1:
        names.add(f"robots[{path[1]}]")
    return names


def _paths(raw: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key and index of a table, depth first."""
    found = []
    items = raw.items() if isinstance(raw, dict) else enumerate(raw) if isinstance(raw, list) else []
    for key, value in items:
        found.append((*prefix, key))
        found += _paths(value, (*prefix, key))
    return found


@st.composite
def broken_scenarios(draw: st.DrawFn) -> tuple[dict[str, Any], tuple[Any, ...]]:
    """The thesis table with one field deleted, replaced by any value, or an unknown key added beside it."""
    raw = THESIS.to_dict()
    path = draw(st.sampled_from(_paths(raw)))
    *head, leaf = path
    parent = raw
    for key in head:
        parent = parent[key]
    action = draw(st.sampled_from(["delete", "replace", "replace", "add"]))
    if action == "delete":
        del parent[leaf]
    elif action == "replace":
        parent[leaf] = draw(VALUES)
    else:
        extra = draw(TEXT.filter(lambda k: k not in (parent if isinstance(parent, dict) else {})))
        if isinstance(parent, dict):
            parent[extra] = draw(VALUES)
            path = (*head, extra)
        else:
            parent.append(draw(VALUES))
            path = tuple(head)
    return raw, path


def _works(scenario: Any, **kwargs: Any) -> None:
    """An accepted input runs, with numbers: the env resets and steps (spin, then the last motion), finite."""
    event("accepted")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        env = parallel_env(scenario, **kwargs)
        observations, _ = env.reset(seed=0)
        for motion in (0, env.scenario.robot.n_motions - 1):
            if env.agents:
                observations, rewards, *_ = env.step(dict.fromkeys(env.agents, motion))
    assert np.isfinite(env.poses).all() and all(np.isfinite(o).all() for o in observations.values())
    assert all(math.isfinite(r) for r in rewards.values())


@FUZZ
@given(broken_scenarios())
def test_a_broken_scenario_table_is_refused_naming_the_field(case):
    raw, path = case
    try:
        scenario = scenario_from_dict(raw, source="fuzz.toml")
    except ValueError as err:
        message = str(err)
        assert message.startswith("fuzz.toml: ")
        _one_line_naming(message, _names_for(path) | ({"file"} if len(path) == 1 else set()))
    else:
        _works(scenario)


def _toml(value: Any) -> str:
    """A TOML value (inline form) for the values the strategies make."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\U{ord(c):08x}" for c in value) + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{_toml(str(k))} = {_toml(v)}" for k, v in value.items()) + "}"


def _surrogates(value: Any) -> bool:
    """Whether a lone surrogate (U+D800..U+DFFF) occurs in a key or string of ``value``."""
    if isinstance(value, str):
        return any(0xD800 <= ord(c) <= 0xDFFF for c in value)
    if isinstance(value, dict):
        return any(_surrogates(k) or _surrogates(v) for k, v in value.items())
    return isinstance(value, list) and any(_surrogates(v) for v in value)


def _toml_file(raw: dict[str, Any]) -> str:
    return "".join(f"{_toml(str(key))} = {_toml(value)}\n" for key, value in raw.items())


@st.composite
def broken_files(draw: st.DrawFn) -> tuple[bytes, set[str]]:
    """A scenario file: a broken table written as TOML, or the thesis file cut, spliced or re-encoded."""
    kind = draw(st.sampled_from(["table", "table", "cut", "splice", "bytes"]))
    if kind == "table":
        raw, path = draw(broken_scenarios())
        assume(not _surrogates(raw))  # a lone surrogate is no Unicode scalar value: TOML cannot write it
        return _toml_file(raw).encode(), _names_for(path) | {"file"}
    text = THESIS_TOML
    if kind == "cut":
        text = text[: draw(st.integers(0, len(text)))]
    elif kind == "splice":
        at = draw(st.integers(0, len(text)))
        text = (
            text[:at] + draw(st.sampled_from(["=", "[", "]]", '"', "\n[robot]\n", "\nx = 1\n", "💥", "\\"])) + text[at:]
        )
    else:
        return text.encode("utf-16"), {"cannot read"}
    return text.encode(), {"invalid TOML", "missing field", "unknown key"} | {f"{k}:" for k in THESIS.to_dict()}


@FUZZ
@given(broken_files())
def test_a_broken_scenario_file_is_refused_in_one_line(tmp_path_factory, case):
    data, names = case
    path = tmp_path_factory.mktemp("fuzz") / "scenario.toml"
    path.write_bytes(data)
    try:
        scenario = load_scenario(path)
    except ValueError as err:
        _one_line_naming(str(err), names | {"robots[", "obstacles[", "robot."})
    else:
        assert tomllib.loads(data.decode())  # accepted only as valid TOML
        _works(scenario)


# -- generator names -------------------------------------------------------------------------

GENERATOR_KEYS = {
    "random": {
        "N": "n_robots", "obstacles": "n_obstacles", "seed": "seed", "arena": "arena_size", "spacing": "min_spacing",
    },
    "thesis_like": {"seed": "seed", "obstacles": "n_obstacles", "radius": "obstacle_radius", "offset": "max_offset"},
}  # fmt: skip
NAME_VALUES = st.one_of(
    INTEGERS.map(str),
    FLOATS.map(repr),
    TEXT,
    st.tuples(INTEGERS, INTEGERS).map(lambda ab: f"{ab[0]}..{ab[1]}"),
    st.sampled_from(["1..", "..3", "0..2..4", "1e400", "-0", "+3", "3.0", "0b11", "1_000", "２"]),
)


@st.composite
def generator_names(draw: st.DrawFn) -> tuple[str, set[str]]:
    generator = draw(st.sampled_from(sorted(GENERATOR_KEYS)))
    keys = GENERATOR_KEYS[generator]
    items = draw(
        st.lists(
            st.tuples(st.sampled_from(sorted(keys)) | st.sampled_from(sorted(keys)) | TEXT, NAME_VALUES),
            min_size=0,
            max_size=4,
        )
    )
    separator = draw(st.sampled_from(["=", "=", "", "=="]))
    name = f"{generator}:" + ",".join(f"{k}{separator}{v}" for k, v in items)
    names = {k for k, _ in items} | {keys.get(k, k) for k, _ in items} | {"could not place", "expected key=value"}
    return name, {n for n in names if n}


@FUZZ
@given(generator_names())
def test_a_bad_generator_name_is_refused_naming_the_key(case):
    name, names = case
    try:
        scenario = load_scenario(name)
    except ValueError as err:
        message = str(err)
        # the name itself, which prefixes the message, holds every key: look after it
        _one_line_naming(message, names, where=message.removeprefix(f"scenario {name!r}: "))
    else:
        _works(scenario)


# -- env arguments ---------------------------------------------------------------------------

ENV_KEYS = [
    "max_steps", "max_cycles", "dt", "goal_tolerance", "disturbance", "distribution", "magnitude", "heading",
    "collision", "n_neighbors", "n_obstacles_observed", "progress_weight", "park_bonus", "time_penalty",
    "collision_penalty", "action_mask", "render_mode",
]  # fmt: skip


@FUZZ
@given(st.dictionaries(st.sampled_from(ENV_KEYS) | st.sampled_from(ENV_KEYS) | TEXT, SCALARS | VALUES, max_size=3))
def test_bad_env_arguments_are_refused_naming_the_argument(kwargs):
    try:
        parallel_env("thesis", **kwargs)
    except ValueError as err:
        _one_line_naming(str(err), set(kwargs) | {"parallel_env: unknown argument", "max_cycles"})
    else:
        _works("thesis", **kwargs)


# -- controller settings ---------------------------------------------------------------------

CONTROLLERS = ["greedy", "random", "nominal", "robust", "cbf", "distributed"]
SETTING_NAMES = [
    "horizon", "faces", "solver", "disturbance_bound", "prune", "node_limit", "time_limit", "move_blocking",
    "epsilon", "seed", "deterministic", "rounds", "safety_radius",
]  # fmt: skip


@FUZZ
@given(
    st.sampled_from(CONTROLLERS),
    st.dictionaries(st.one_of(st.sampled_from(SETTING_NAMES), TEXT), VALUES, min_size=1, max_size=2),
)
def test_bad_controller_settings_in_a_scenario_are_refused_naming_the_setting(name, table):
    raw = THESIS.to_dict()
    raw["controllers"] = {name: table}
    try:
        scenario = scenario_from_dict(raw, source="fuzz.toml")
        controller = make_controller(name, scenario)
    except ValueError as err:
        _one_line_naming(str(err), {str(k) for k in table} | {"unknown setting"})
    else:
        event("accepted")
        assert len(controller.act(scenario.starts)) == scenario.n_robots


# -- the command line ------------------------------------------------------------------------

BASE = ["--controller", "greedy", "--max-steps", "2", "--workers", "1", "--no-progress"]
FLAGS = [
    "--episodes", "--seed", "--seeds", "--max-steps", "--workers", "--magnitude", "--heading", "--disturbance",
    "--distribution", "--scenario", "--controller", "--horizon", "--faces", "--json", "--plot", "--results",
]  # fmt: skip
FLAG_VALUES = st.one_of(
    INTEGERS.map(str),
    FLOATS.map(repr),
    TEXT,
    st.tuples(st.integers(-3, 5), st.integers(-3, 5)).map(lambda ab: f"{ab[0]}..{ab[1]}"),
    st.sampled_from(["random:N=2,seed=0", "random:N=0", "thesis_like:seed=x", "ppo:missing.zip", "all,nope", "/", "."]),
)


def _flag_names(flag: str) -> set[str]:
    bare = flag.removeprefix("--")
    return {flag, bare, bare.replace("-", "_"), bare.replace("-", "_").removeprefix("shield_")}


@settings(FUZZ, max_examples=CLI_EXAMPLES)
@given(st.lists(st.tuples(st.sampled_from(FLAGS), FLAG_VALUES), min_size=1, max_size=2), st.booleans())
def test_bad_command_line_values_end_in_one_line_naming_the_flag(tmp_path_factory, given_flags, shield):
    argv = list(BASE) + (["--shield"] if shield else [])
    for flag, value in given_flags:
        if flag in ("--json", "--plot", "--results"):
            value = str(tmp_path_factory.mktemp("cli") / value.replace("/", "_")) if value not in ("/", ".") else value
        argv += [flag, value] if not value.startswith("-") else [f"{flag}={value}"]
    out, err = StringIO(), StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = swarm_eval(argv)
        except SystemExit as exit_:  # argparse's own errors
            code = exit_.code
    lines = err.getvalue().splitlines()
    if code == 0:
        event("accepted")
        assert "| greedy" in out.getvalue()
        return
    assert code in (1, 2), (argv, code, err.getvalue())
    assert len(lines) == 1 and lines[0].startswith("swarm-eval: error: "), (argv, err.getvalue())
    # "model": the setting that ppo:PATH fills (a --controller value names its file)
    names = set().union(*(_flag_names(f) for f, _ in given_flags)) | {"scenario", "controller", "results", "model"}
    _one_line_naming(lines[0], names)


def test_a_huge_shield_horizon_is_refused_naming_it(capsys):
    code = swarm_eval([*BASE, "--shield", "--shield-horizon", str(2**63 - 1)])
    assert code == 2 and "horizon" in capsys.readouterr().err
