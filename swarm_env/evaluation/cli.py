"""``swarm-eval``: run any controller on any scenario and write the JSON of SPEC section 6.

Examples::

    swarm-eval --controller greedy --scenario thesis --json greedy.json
    swarm-eval --controller robust --disturbance multiplicative --episodes 10 --plot robust.png
    swarm-eval --controller all --scenario swap
    swarm-eval --controller orca --actuation continuous --scenario 'random:N=5,obstacles=3,seed=77' --seeds 0..9

Controllers come from the registry (entry points, :mod:`swarm_env.evaluation.registry`); their
settings flags come from each controller's settings dataclass (:mod:`swarm_env.evaluation.flags`).
One rule for a settings flag: it is passed to every selected controller that declares the
setting, and it is an error when none of them does.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import typing
from pathlib import Path
from typing import Any

from swarm_env.disturbances import disturbance_kinds
from swarm_env.evaluation import actuation, flags
from swarm_env.evaluation.registry import (
    GROUP,
    controller_class,
    controller_names,
    split_name,
    wrapper_class,
    wrapper_names,
)
from swarm_env.evaluation.report import SCHEMA_ALL, build_result, format_table
from swarm_env.evaluation.runner import describe_disturbance, run_episode
from swarm_env.evaluation.sweep import EpisodeTask, build, default_workers, grid, run_sweep
from swarm_env.noise import distribution_names
from swarm_env.scenario import expand_scenarios, load_scenario
from swarm_env.validation import check_count, check_int, parse_int_range


def _settings_classes(names: list[str]) -> tuple[dict[str, type], list[str]]:
    """Settings dataclass of each named controller; names whose class cannot load are skipped (listed)."""
    classes, missing = {}, []
    for name in names:
        try:
            classes[name] = controller_class(name).settings_class
        except ValueError:
            missing.append(name)
    return classes, missing


def _add_settings_flags(group: flags.ArgumentAdder, classes: dict[str, type]) -> dict[str, list[str]]:
    """One flag per setting of the given controllers, built from their settings dataclasses.

    Returns:
        setting name -> the controllers that declare it (the ones a given flag is passed to).
    """
    owners: dict[str, list[str]] = {}
    for name, cls in classes.items():
        argument = controller_class(name).argument
        for f in dataclasses.fields(cls):
            if f.name != argument:
                owners.setdefault(f.name, []).append(name)
    for setting in owners:
        # A flag that one owner takes as one or more values does so for all: each owner's
        # value is finished by flags.finish_value (a single value stays a number).
        forms = [flags.argument_options(classes[name], setting) for name in owners[setting]]
        options = next((o for o in forms if "nargs" in o), forms[0])
        options.pop("finish", None)
        defaults = "; ".join(
            f"{name}: {flags.describe_default(flags.field_default(classes[name], setting))}" for name in owners[setting]
        )
        text = _shared_help(setting, {name: classes[name] for name in owners[setting]})
        group.add_argument(
            flags.flag_name(setting),
            dest=setting,
            default=None,
            help=f"{text} (default: {defaults})".replace("%", "%%"),
            **options,
        )
    return owners


def _shared_help(setting: str, classes: dict[str, type]) -> str:
    """The help of a flag that several controllers take: true for each of them.

    One text when the controllers' field docstrings agree; else each text, labelled with the
    controllers it describes (``[cbf] One step ... [nominal, robust] Prediction horizon ...``).
    """
    texts: dict[str, list[str]] = {}
    for name, cls in classes.items():
        texts.setdefault(flags.field_docs(cls).get(setting, ""), []).append(name)
    if len(texts) == 1:
        return next(iter(texts))
    return " ".join(f"[{', '.join(names)}] {text}".strip() for text, names in texts.items())


def _controller_names(text: str) -> list[str]:
    """``nominal``, ``all``, or a comma list such as ``all,ppo:run/model.zip``.

    ``all`` is every registered controller that takes no argument and whose package imports.
    """
    names: list[str] = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        for name in _all_controllers() if item == "all" else [item]:
            if name not in names:
                names.append(name)
    if not names:
        raise ValueError(f"controller: expected a name, got {text!r}")
    return names


def _all_controllers() -> list[str]:
    names = []
    for name in controller_names():
        try:
            cls = controller_class(name)
        except ValueError:
            continue
        if cls.argument is None:
            names.append(name)
    return names


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: its usage lists every settings flag, tens of lines."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(controllers: list[str] | None = None) -> tuple[argparse.ArgumentParser, dict[str, list[str]]]:
    """The ``swarm-eval`` parser, with the settings flags of ``controllers`` (``None``: every registered one).

    Returns:
        ``(parser, owners)``: owners maps each setting flag to the controllers that declare it.
    """
    registered = controller_names()
    parser = OneLineParser(
        prog="swarm-eval",
        description="Evaluate a parking controller in closed loop and write the swarm-eval/1 JSON.",
        epilog=f"registered controllers (entry points, group {GROUP!r}): {', '.join(registered)}",
    )
    parser.add_argument(
        "--controller",
        default="nominal",
        help=f"one of {', '.join(registered)} (ppo takes ppo:PATH to a model.zip), 'all' (every one that needs no "
        "argument), or a comma list such as 'all,ppo:PATH' (default: nominal)",
    )
    parser.add_argument(
        "--scenario",
        nargs="+",
        default=["thesis"],
        help="one or more scenarios: built-in name, TOML path or random:N=..,obstacles=..,seed=.. where one field "
        "may be a range A..B (seed=0..99: 100 layouts, one row) (default: thesis)",
    )
    parser.add_argument("--disturbance", choices=disturbance_kinds(), help="override the kind")
    parser.add_argument("--distribution", choices=distribution_names(), help="override the noise distribution")
    parser.add_argument("--magnitude", type=float, help="override the disturbance magnitude")
    parser.add_argument("--heading", type=float, help="override the heading disturbance d3")
    parser.add_argument("--episodes", type=int, default=1, help="number of episodes, seeds S, S+1, ... (default: 1)")
    parser.add_argument("--seed", type=int, default=0, help="first seed S (default: 0)")
    parser.add_argument("--seeds", help="seeds A..B inclusive, instead of --seed/--episodes (default: S..S+episodes-1)")
    parser.add_argument("--max-steps", type=int, help="cap on the episode length (default: the scenario's)")
    parser.add_argument(
        "--workers", type=int, help=f"episodes in parallel, local processes (default: all cores, {default_workers()})"
    )
    parser.add_argument(
        "--ray", action="store_true", help="run the episodes on Ray (extra 'cluster'; a local instance of its own)"
    )
    parser.add_argument(
        "--ray-address", help="run on the running Ray cluster at this address (host:port, as `ray start` prints)"
    )
    parser.add_argument(
        "--results", type=Path, help="append one JSON line per finished episode to this .jsonl or .jsonl.gz file"
    )
    parser.add_argument("--resume", action="store_true", help="with --results: skip the episodes the file holds")
    parser.add_argument("--json", type=Path, help="write the JSON report (computed from the episode lines) here")
    parser.add_argument(
        "--plot", type=Path, help="draw the first episode here (PNG); with several controllers, one file each"
    )
    parser.add_argument(
        "--shield",
        action="store_true",
        help="run every controller behind the safety shield (its unsafe proposals overridden, SPEC section 10)",
    )
    actuation.add_flag(parser)
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    classes, missing = _settings_classes(registered if controllers is None else controllers)
    title = "controller settings (override [controllers.*] of the scenario; passed to the controllers that have them)"
    owners = _add_settings_flags(parser.add_argument_group(title), classes)
    _add_wrapper_flags(parser)
    if missing:
        parser.epilog += f"; not importable here, settings not listed: {', '.join(missing)}"
    return parser, owners


def _wrapper_classes() -> dict[str, type]:
    """Settings dataclass of each registered wrapper whose class loads."""
    classes = {}
    for name in wrapper_names():
        try:
            classes[name] = wrapper_class(name).settings_class
        except ValueError:
            continue
    return classes


def _add_wrapper_flags(parser: argparse.ArgumentParser) -> None:
    """``--<wrapper>-<setting>`` for every setting of every wrapper: the wrapper's own, apart from the controllers'."""
    for name, cls in _wrapper_classes().items():
        title = f"{name} settings (with --{name}; override [controllers.{name}] of the scenario)"
        flags.add_dataclass_arguments(parser.add_argument_group(title), cls, defaults=False, prefix=name)


def _wrapper_settings(args: argparse.Namespace, wrapper: str | None) -> dict[str, Any]:
    """The given ``--<wrapper>-<setting>`` flags of the selected wrapper; those of another wrapper are an error."""
    chosen: dict[str, Any] = {}
    for name, cls in _wrapper_classes().items():
        given = flags.given_values(cls, args, prefix=name)
        if name == wrapper:
            chosen = given
        elif given:
            raise ValueError(f"{flags.flag_name(f'{name}_{next(iter(given))}')}: needs --{name}")
    return chosen


def _selected_controllers(argv: list[str]) -> list[str] | None:
    """The ``--controller`` value of ``argv`` resolved to names (``None`` for ``--help``: list them all)."""
    if any(a in ("-h", "--help") for a in argv):
        return None
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--controller", default="nominal")
    known, _ = pre.parse_known_args(argv)
    return [split_name(n)[0] for n in _controller_names(known.controller)]


def _unknown_flags(unknown: list[str], selected: str) -> str:
    """The error for flags none of the selected controllers has, naming those that do have them."""
    _, everywhere = build_parser(None)
    for item in unknown:
        setting = item.lstrip("-").partition("=")[0].replace("-", "_")
        if item.startswith("--") and setting in everywhere:
            return (
                f"{item.partition('=')[0]}: {selected!r} has no setting {setting!r} "
                f"(it is a setting of {', '.join(everywhere[setting])})"
            )
    return f"unrecognized arguments: {' '.join(unknown)}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser, owners = build_parser(_selected_controllers(argv))
    except ValueError as err:
        print(f"swarm-eval: error: {err}", file=sys.stderr)
        return 2
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        parser.error(_unknown_flags(unknown, args.controller))
    try:
        return _run(args, owners)
    except ValueError as err:
        print(f"swarm-eval: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a results, JSON or figure file the OS refuses: the run failed, not its arguments
        print(f"swarm-eval: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        # every finished episode is already in --results: the sweep's state is that file alone
        then = ", continue with --resume" if args.results is not None else ""
        print(f"swarm-eval: interrupted{then}", file=sys.stderr)
        return 130


def seed_range(args: argparse.Namespace) -> list[int]:
    """The seeds of the sweep: ``--seeds A..B`` (inclusive) or ``--seed S --episodes N``."""
    if args.seeds is None:
        check_count("episodes", check_int("episodes", args.episodes, 1))
        return list(range(check_int("seed", args.seed, 0), args.seed + args.episodes))
    if args.episodes != 1 or args.seed != 0:
        raise ValueError("seeds: give either --seeds A..B or --seed/--episodes, not both")
    return list(parse_int_range("seeds", args.seeds))


def _plan(args: argparse.Namespace, owners: dict[str, list[str]]) -> tuple[list[EpisodeTask], dict[tuple, dict]]:
    """The sweep's tasks, and per (controller, group) the controller built once here (to check its settings)."""
    overrides = {k: getattr(args, k) for k in ("disturbance", "distribution", "magnitude", "heading")}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if args.max_steps is not None:
        check_int("max_steps", args.max_steps, 1)
    given = {name: getattr(args, name) for name in owners if getattr(args, name) is not None}
    names = _controller_names(args.controller)
    wrapper = "shield" if args.shield else None
    wrapped = _wrapper_settings(args, wrapper)
    actuation.check(args.actuation, names, wrapper)
    groups = [(text, expand_scenarios(text)) for text in dict.fromkeys(args.scenario)]
    settings = {}
    for name in names:
        base, _ = split_name(name)
        cls = controller_class(base).settings_class
        settings[name] = {k: flags.finish_value(cls, k, v) for k, v in given.items() if base in owners[k]}
        if wrapped:
            settings[name][wrapper] = wrapped
    heads = {}
    for name in names:
        for group, scenarios in groups:
            scenario = load_scenario(scenarios[0])
            scenario = scenario.with_overrides(**overrides) if overrides else scenario
            controller = build(name, scenario, settings[name], wrapper)
            heads[name, group] = {"scenario": scenario, "controller": controller}
    tasks = grid(names, groups, seed_range(args), settings.__getitem__, overrides, args.max_steps, wrapper)
    return tasks, heads


def _run(args: argparse.Namespace, owners: dict[str, list[str]]) -> int:
    if args.resume and args.results is None:
        raise ValueError("resume: needs --results FILE.jsonl to resume from")
    for name in ("json", "plot", "results"):
        path = getattr(args, name)
        if path is not None and "\0" in str(path):
            raise ValueError(f"{name}: {str(path)!r}: a file name cannot hold a null byte")
        if path is not None and name != "results" and path.is_dir():  # results: the sweep says so, as a library call
            raise ValueError(f"{name}: {str(path)!r} is a directory, expected a file name")
    if args.plot is not None and args.plot.suffix:
        _check_figure_format(args.plot)
    tasks, heads = _plan(args, owners)
    lines = run_sweep(
        tasks,
        workers=args.workers,
        backend="ray" if args.ray or args.ray_address else "process",
        results=args.results,
        resume=args.resume,
        ray_address=args.ray_address,
        show_progress=False if args.no_progress else None,
        **actuation.runner_and_key(args.actuation),
    )
    results = []
    for (name, group), head in heads.items():
        records = [line for line in lines if line["controller"] == name and line["group"] == group]
        controller, scenario = head["controller"], head["scenario"]
        result = build_result(controller.name, group, describe_disturbance(scenario), controller.settings_dict, records)
        results.append(result if args.actuation == "motions" else {**result, "actuation": args.actuation})
        if args.plot:
            _plot(args.plot, len(heads) > 1, name, group, controller, tasks, args.actuation)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload: Any = results[0] if len(results) == 1 else {"schema": SCHEMA_ALL, "results": results}
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    print(format_table([{**r, "controller": actuation.label(r["controller"], args.actuation)} for r in results]))
    return 0


def _check_figure_format(path: Path) -> None:
    """A ``--plot`` file name whose extension matplotlib can write, checked before any episode runs."""
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    if path.suffix[1:].lower() not in formats:
        raise ValueError(
            f"plot: {str(path)!r}: unknown figure format {path.suffix!r}; expected one of {sorted(formats)}"
        )


def _plot(
    path: Path, several: bool, name: str, group: str, controller: Any, tasks: list[EpisodeTask], actuated: str
) -> None:
    """Rerun the first episode of (controller, group) here (same seed, same bits) and draw it."""
    from swarm_env.evaluation.plots import plot_episode

    task = next(t for t in tasks if t.controller == name and t.group == group)
    scenario = task.load_scenario()
    if several:
        label = "".join(c if c.isalnum() else "_" for c in f"{split_name(name)[0]}_{group}").strip("_")
        path = path.with_name(f"{path.stem}_{label}{path.suffix}")
    title = f"{actuation.label(controller.name, actuated)} on {scenario.name}"
    if actuated != "motions":
        actuation.plot_continuous(task, scenario, path, title)
        return
    plot_episode(run_episode(controller, scenario, task.seed, max_steps=task.max_steps), scenario, path, title=title)


if __name__ == "__main__":
    raise SystemExit(main())
