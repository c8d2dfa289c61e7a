"""``swarm-eval``: run any controller on any scenario and write the JSON of SPEC section 6.

Examples::

    swarm-eval --controller greedy --scenario thesis --json greedy.json
    swarm-eval --controller robust --disturbance multiplicative --episodes 10 --plot robust.png
    swarm-eval --controller all --scenario swap
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from baselines.evaluate import evaluate
from baselines.registry import CONTROLLERS, available_controllers, controller_class, make_controller
from swarm_env.scenario import load_scenario

#: CLI flag (dest) -> controller setting name. Only flags given on the command line are passed.
SETTING_FLAGS = {
    "horizon": "horizon",
    "faces": "faces",
    "blocking": "blocking",
    "epsilon": "epsilon",
    "quantile": "quantile",
    "terminal_cost": "terminal_cost",
    "time_limit": "time_limit",
    "reference_rate": "reference_rate",
    "disturbance_bound": "disturbance_bound",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-eval",
        description="Evaluate a parking controller in closed loop and write the swarm-eval/1 JSON.",
    )
    parser.add_argument(
        "--controller",
        default="nominal",
        help=f"one of {', '.join(CONTROLLERS)}, ppo:PATH (a trained model.zip), 'all' (every built-in), "
        "or a comma list such as 'all,ppo:PATH' (default: nominal)",
    )
    parser.add_argument(
        "--scenario", default="thesis", help="built-in name, TOML path or random:N=..,obstacles=..,seed=.."
    )
    parser.add_argument("--disturbance", choices=["none", "multiplicative", "additive"], help="override the kind")
    parser.add_argument("--distribution", choices=["bounded", "gaussian"], help="override the distribution")
    parser.add_argument("--magnitude", type=float, help="override the disturbance magnitude")
    parser.add_argument("--heading", type=float, help="override the heading disturbance d3")
    parser.add_argument("--episodes", type=int, default=1, help="number of episodes (seeds S, S+1, ...)")
    parser.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--max-steps", type=int, help="cap on the episode length (default: the scenario's)")
    parser.add_argument("--json", type=Path, help="write the JSON here")
    parser.add_argument(
        "--plot", type=Path, help="draw the first episode here (PNG); with 'all', one file per controller"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    tuning = parser.add_argument_group("controller settings (override [controllers.*] of the scenario)")
    tuning.add_argument("--horizon", type=int, help="prediction horizon N_p")
    tuning.add_argument("--faces", type=int, help="number of polytope faces n")
    tuning.add_argument("--blocking", type=int, help="move blocking: hold each motion this many steps")
    tuning.add_argument("--epsilon", type=float, help="stochastic: allowed violation probability")
    tuning.add_argument("--quantile", choices=["cantelli", "gaussian"], help="stochastic: tightening quantile")
    tuning.add_argument(
        "--terminal-cost",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="switching MPCs: add the geodesic cost-to-go at the horizon end (our addition)",
    )
    tuning.add_argument("--time-limit", type=float, help="switching MPCs: time budget per step (s)")
    tuning.add_argument("--reference-rate", type=float, help="tube: D_p, reference motion per step (m)")
    tuning.add_argument("--disturbance-bound", type=float, help="tube: D_M, disturbance bound of the tube (m)")
    return parser


def _settings_for(name: str, given: dict[str, Any], strict: bool) -> dict[str, Any]:
    """Settings to pass to controller ``name``: all given (strict) or only those it accepts (``all``)."""
    if strict:
        return given
    if name.startswith("ppo:"):
        return {}
    accepted = {f.name for f in dataclasses.fields(controller_class(name).settings_class)}
    return {k: v for k, v in given.items() if k in accepted}


def _controller_names(text: str) -> list[str]:
    """``nominal``, ``all``, or a comma list such as ``all,ppo:run/model.zip`` (``all``: every built-in)."""
    names: list[str] = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        for name in available_controllers() if item == "all" else [item]:
            if name not in names:
                names.append(name)
    if not names:
        raise ValueError(f"controller: expected a name, got {text!r}")
    return names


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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except ValueError as err:
        print(f"swarm-eval: error: {err}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    overrides = {
        k: getattr(args, k)
        for k in ("disturbance", "distribution", "magnitude", "heading")
        if getattr(args, k) is not None
    }
    scenario = load_scenario(args.scenario)
    if overrides:
        scenario = scenario.with_overrides(**overrides)
    given = {setting: getattr(args, flag) for flag, setting in SETTING_FLAGS.items() if getattr(args, flag) is not None}
    names = _controller_names(args.controller)
    several = len(names) > 1
    results = []
    for name in names:
        controller = make_controller(name, scenario, **_settings_for(name, given, strict=not several))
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
            from baselines.plots import plot_episode

            path = args.plot if not several else args.plot.with_name(f"{args.plot.stem}_{name}{args.plot.suffix}")
            plot_episode(
                episodes[0],
                scenario,
                path,
                title=f"{result['controller']} on {scenario.name}",
                tube_radius=getattr(controller, "tube_radius", None),
            )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload: Any = results[0] if not several else {"schema": "swarm-eval-all/1", "results": results}
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    print(format_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
