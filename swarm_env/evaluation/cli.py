"""``swarm-eval``: run any controller on any scenario and write the JSON of SPEC section 6.

Examples::

    swarm-eval --controller greedy --scenario thesis --json greedy.json
    swarm-eval --controller robust --disturbance multiplicative --episodes 10 --plot robust.png
    swarm-eval --controller all --scenario swap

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
from pathlib import Path
from typing import Any

from swarm_env.evaluation import flags
from swarm_env.evaluation.registry import GROUP, controller_class, controller_names, make_controller, split_name
from swarm_env.evaluation.runner import evaluate
from swarm_env.scenario import load_scenario


def _settings_classes(names: list[str], strict: bool) -> tuple[dict[str, type], list[str]]:
    """Settings dataclass of each named controller; names whose class cannot load are skipped (listed)."""
    classes, missing = {}, []
    for name in names:
        try:
            classes[name] = controller_class(name).settings_class
        except ValueError:
            if strict:
                raise
            missing.append(name)
    return classes, missing


def _add_settings_flags(group: argparse._ArgumentGroup, classes: dict[str, type]) -> dict[str, list[str]]:
    """One flag per setting of the given controllers, built from their settings dataclasses.

    Returns:
        setting name -> the controllers that declare it (the ones a given flag is passed to).
    """
    owners: dict[str, list[str]] = {}
    first: dict[str, type] = {}
    for name, cls in classes.items():
        argument = controller_class(name).argument
        for f in dataclasses.fields(cls):
            if f.name != argument:
                owners.setdefault(f.name, []).append(name)
                first.setdefault(f.name, cls)
    for setting, cls in first.items():
        options = flags.argument_options(cls, setting)
        options.pop("finish", None)
        defaults = "; ".join(
            f"{name}: {flags.describe_default(flags.field_default(classes[name], setting))}" for name in owners[setting]
        )
        text = flags.field_docs(cls).get(setting, "")
        group.add_argument(
            flags.flag_name(setting), dest=setting, default=None, help=f"{text} (default: {defaults})", **options
        )
    return owners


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


def build_parser(controllers: list[str] | None = None) -> tuple[argparse.ArgumentParser, dict[str, list[str]]]:
    """The ``swarm-eval`` parser, with the settings flags of ``controllers`` (``None``: every registered one).

    Returns:
        ``(parser, owners)``: owners maps each setting flag to the controllers that declare it.
    """
    registered = controller_names()
    parser = argparse.ArgumentParser(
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
        default="thesis",
        help="built-in name, TOML path or random:N=..,obstacles=..,seed=.. (default: thesis)",
    )
    parser.add_argument("--disturbance", choices=["none", "multiplicative", "additive"], help="override the kind")
    parser.add_argument("--distribution", choices=["bounded", "gaussian"], help="override the distribution")
    parser.add_argument("--magnitude", type=float, help="override the disturbance magnitude")
    parser.add_argument("--heading", type=float, help="override the heading disturbance d3")
    parser.add_argument("--episodes", type=int, default=1, help="number of episodes, seeds S, S+1, ... (default: 1)")
    parser.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    parser.add_argument("--max-steps", type=int, help="cap on the episode length (default: the scenario's)")
    parser.add_argument("--json", type=Path, help="write the JSON here")
    parser.add_argument(
        "--plot", type=Path, help="draw the first episode here (PNG); with several controllers, one file each"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    classes, missing = _settings_classes(registered if controllers is None else controllers, strict=False)
    title = "controller settings (override [controllers.*] of the scenario; passed to the controllers that have them)"
    owners = _add_settings_flags(parser.add_argument_group(title), classes)
    if missing:
        parser.epilog += f"; not importable here, settings not listed: {', '.join(missing)}"
    return parser, owners


def _selected_controllers(argv: list[str]) -> list[str] | None:
    """The ``--controller`` value of ``argv`` resolved to names (``None`` for ``--help``: list them all)."""
    if any(a in ("-h", "--help") for a in argv):
        return None
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--controller", default="nominal")
    known, _ = pre.parse_known_args(argv)
    return [split_name(n)[0] for n in _controller_names(known.controller)]


def format_table(results: list[dict[str, Any]]) -> str:
    """Side-by-side markdown table of several swarm-eval results."""
    header = (
        "| controller | success | collisions | median parked step | min robot clr (m) | min obstacle clr (m) "
        "| fallbacks | solve median (ms) | solve p95 (ms) |"
    )
    lines = [header, "|" + "---|" * 9]
    for r in results:
        s = r["summary"]
        lines.append(
            f"| {r['controller']} | {s['success_rate']:.0%} | {s['collision_rate']:.0%} "
            f"| {_fmt(s['median_parked_step'])} "
            f"| {_fmt(s['min_robot_clearance'])} | {_fmt(s['min_obstacle_clearance'])} | {s['fallbacks']} "
            f"| {_fmt(s['solve_time_ms_median'])} | {_fmt(s['solve_time_ms_p95'])} |"
        )
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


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


def _run(args: argparse.Namespace, owners: dict[str, list[str]]) -> int:
    overrides = {
        k: getattr(args, k)
        for k in ("disturbance", "distribution", "magnitude", "heading")
        if getattr(args, k) is not None
    }
    scenario = load_scenario(args.scenario)
    if overrides:
        scenario = scenario.with_overrides(**overrides)
    given = {name: getattr(args, name) for name in owners if getattr(args, name) is not None}
    names = _controller_names(args.controller)
    several = len(names) > 1
    results = []
    for name in names:
        base, _ = split_name(name)
        cls = controller_class(base).settings_class
        settings = {k: flags.finish_value(cls, k, v) for k, v in given.items() if base in owners[k]}
        controller = make_controller(name, scenario, **settings)
        result, episodes = evaluate(
            controller,
            scenario,
            episodes=args.episodes,
            seed=args.seed,
            max_steps=args.max_steps,
            show_progress=False if args.no_progress else None,
        )
        results.append(result)
        if args.plot:
            from swarm_env.evaluation.plots import plot_episode

            path = args.plot if not several else args.plot.with_name(f"{args.plot.stem}_{base}{args.plot.suffix}")
            plot_episode(episodes[0], scenario, path, title=f"{result['controller']} on {scenario.name}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload: Any = results[0] if not several else {"schema": "swarm-eval-all/1", "results": results}
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    print(format_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
