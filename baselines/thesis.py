"""``swarm-thesis``: rerun the seed's four experiments (its figures 3-6) on the thesis scenario.

Each controller runs with the disturbance the seed pairs it with (SPEC section 6); random
disturbances get several seeds and the figure shows seed 0. Writes ``DIR/thesis.md`` (our
outcome beside the seed's stated one), ``DIR/<experiment>.json`` (swarm-eval/1) and
``DIR/<experiment>.png``; ``--animate`` adds ``DIR/<experiment>.gif``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from swarm_env.evaluation.registry import make_controller
from swarm_env.evaluation.runner import evaluate
from swarm_env.scenario import Scenario, load_scenario


@dataclass(frozen=True)
class Experiment:
    """One of the seed's simulations: controller, disturbance, and what the seed says happened."""

    key: str
    figure: int
    controller: str
    disturbance: dict[str, Any]
    settings: dict[str, Any]
    seed_outcome: str
    #: Does the seed say the robots reach their goals? (the claim we compare against)
    seed_reaches_goals: bool
    #: Where our formulation departs from the seed's, and why (empty: none).
    our_changes: str = ""


EXPERIMENTS = (
    Experiment("nominal", 3, "nominal", {"disturbance": "none"}, {}, "reaches the goals, no collision", True),
    Experiment(
        "robust",
        4,
        "robust",
        {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4},
        {},
        "too conservative: fails to reach the goals",
        False,
    ),
    Experiment(
        "stochastic",
        5,
        "stochastic",
        {"disturbance": "multiplicative", "distribution": "gaussian", "magnitude": 0.4},
        {"epsilon": 0.1},
        "reaches the goals",
        True,
    ),
    Experiment(
        "tube",
        6,
        "tube",
        {"disturbance": "none"},
        {},
        "reaches the goals, robots inside their tubes",
        True,
        "the reference QP (26) aims at a geodesic 'carrot' 1.5 N_p D_p ahead on a collision-free path instead of "
        "the goal itself, and two references stalled head-on for 40 steps make one of them back off (our "
        "additions): with the goal as target, two references stall for good at the inflated obstacles "
        "(radius 0.15 + 0.055 + R_M), a local minimum of the convex QP (SPEC 5.4).",
    ),
)


def _describe_disturbance(scenario: Scenario) -> str:
    d = scenario.disturbance
    if d.kind == "none":
        return "none"
    return f"{d.kind} {d.distribution}, magnitude {d.magnitude:g}"


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "—"
    if isinstance(x, float) and x.is_integer():
        return str(int(x))
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _median_worst_distance(records: list[dict[str, Any]]) -> float:
    """Median over seeds of the largest final robot-to-goal distance (m)."""
    worst = sorted(max(r["final_distance"]) for r in records)
    return worst[len(worst) // 2]


def _agreement(exp: Experiment, summary: dict[str, Any]) -> str:
    reached = summary["success_rate"] > 0.5
    collided = summary["collision_rate"] > 0
    if collided:
        return "**differs**: collisions occurred"
    if reached == exp.seed_reaches_goals:
        return "agrees"
    return "**differs**: " + ("ours reaches the goals" if reached else "ours does not reach the goals")


def run(out: Path, seeds: int = 10, animate: bool = False, max_steps: int | None = None, quiet: bool = False) -> Path:
    """Run the four experiments, write figures, JSON and ``thesis.md`` into ``out``."""
    from swarm_env.evaluation.plots import animate_episode, plot_episode

    out.mkdir(parents=True, exist_ok=True)
    base = load_scenario("thesis")
    rows = []
    started = time.perf_counter()
    for exp in EXPERIMENTS:
        scenario = base.with_overrides(**exp.disturbance)
        controller = make_controller(exp.controller, scenario, **exp.settings)
        episodes = seeds if scenario.disturbance.kind != "none" else 1
        t0 = time.perf_counter()
        result, runs = evaluate(
            controller,
            scenario,
            episodes=episodes,
            seed=0,
            max_steps=max_steps,
            show_progress=False if quiet else None,
            label=f"fig. {exp.figure} {exp.controller}",
        )
        wall = time.perf_counter() - t0
        result["experiment"] = {"figure": exp.figure, "seed_outcome": exp.seed_outcome, "wall_time_s": round(wall, 1)}
        (out / f"{exp.key}.json").write_text(json.dumps(result, indent=2) + "\n")
        title = f"Fig. {exp.figure}: {exp.controller} MPC"
        plot_episode(runs[0], scenario, out / f"{exp.key}.png", title=title)
        if animate:
            animate_episode(runs[0], scenario, out / f"{exp.key}.gif", title=title)
        rows.append((exp, scenario, result, wall))
        if not quiet:
            s = result["summary"]
            print(f"fig. {exp.figure} {exp.controller}: success {s['success_rate']:.0%}, {wall:.1f} s", file=sys.stderr)
    total = time.perf_counter() - started
    path = out / "thesis.md"
    path.write_text(_report(rows, total))
    return path


def _report(rows: list[tuple[Experiment, Scenario, dict[str, Any], float]], total: float) -> str:
    lines = [
        "# The seed's experiments on the thesis scenario",
        "",
        f"Generated by `swarm-thesis` on {datetime.now(UTC):%Y-%m-%d %H:%M} UTC, "
        f"{platform.machine()}, Python {platform.python_version()}, {total:.0f} s in all.",
        "Success: every robot parked (|p - goal| <= 0.05 m) with no collision. Parked step: median over seeds.",
        "Final distances and clearances are those of seed 0 / the minimum over seeds.",
        "",
        "| fig. | controller | disturbance | seeds | success | parked step | final distance seed 0 (m) "
        "| min robot clr (m) | min obstacle clr (m) | fallbacks | solve median / p95 (ms) | seed's outcome | ours |",
        "|" + "---|" * 13,
    ]
    notes = []
    for exp, scenario, result, _wall in rows:
        s = result["summary"]
        e0 = result["episodes"][0]
        dist = ", ".join(f"{d:.3f}" for d in e0["final_distance"])
        agreement = _agreement(exp, s)
        lines.append(
            f"| {exp.figure} | {exp.controller} | {_describe_disturbance(scenario)} | {s['episodes']} "
            f"| {s['success_rate']:.0%} | {_fmt(s['median_parked_step'])} | {dist} | {_fmt(s['min_robot_clearance'])} "
            f"| {_fmt(s['min_obstacle_clearance'])} | {s['fallbacks']} "
            f"| {_fmt(s['solve_time_ms_median'])} / {_fmt(s['solve_time_ms_p95'])} | {exp.seed_outcome} | {agreement} |"
        )
        notes += _notes(exp, scenario, result, agreement)
    lines += ["", "Notes:", "", *notes, ""]
    lines.append("Settings of each run are in its JSON (`settings`); figures show seed 0 and the last plan's horizon.")
    return "\n".join(lines) + "\n"


def _notes(exp: Experiment, scenario: Scenario, result: dict[str, Any], agreement: str) -> list[str]:
    """The report's notes on one experiment: design bounds, failures and where we differ from the seed."""
    s = result["summary"]
    e0 = result["episodes"][0]
    notes = []
    if exp.controller == "stochastic":
        notes.append(
            f"- Stochastic MPC: empirical per-robot-step polytope-constraint violation rate "
            f"{s['constraint_violation_rate']:.4f} against the design bound epsilon = "
            f"{result['settings'].get('epsilon', 0.1)}."
        )
    if exp.controller == "tube" and "tube_radius" in e0:
        notes.append(
            f"- Tube MPC: R_M = {e0['tube_radius']} m; largest robot-to-reference distance seen "
            f"{e0['max_reference_error']} m (must stay <= R_M)."
        )
    if s["success_rate"] < 1:
        far = [
            f"robot {i} ends {d:.2f} m from its goal"
            for i, d in enumerate(e0["final_distance"])
            if d > scenario.goal_tolerance
        ]
        notes.append(
            f"- Fig. {exp.figure} ({exp.controller}), seed 0: "
            + ("; ".join(far) if far else "all robots parked")
            + f"; success in {s['success_rate']:.0%} of {s['episodes']} seeds."
        )
    if exp.our_changes:
        notes.append(f"- Fig. {exp.figure} ({exp.controller}) differs from the seed's formulation: {exp.our_changes}")
    if agreement != "agrees":
        notes.append(
            f"- Fig. {exp.figure} ({exp.controller}) differs from the seed: the seed says "
            f'"{exp.seed_outcome}"; we measured success {s["success_rate"]:.0%}, collisions in '
            f"{s['collision_rate']:.0%} of the seeds, median final distance "
            f"{_fmt(_median_worst_distance(result['episodes']))} m. "
            "Reported as measured, not tuned away."
        )
    return notes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="swarm-thesis", description="Rerun the seed's four experiments (figs. 3-6).")
    parser.add_argument("--out", type=Path, default=Path("thesis_results"), help="output folder")
    parser.add_argument("--seeds", type=int, default=10, help="seeds for the randomly disturbed experiments")
    parser.add_argument("--animate", action="store_true", help="also write an animated GIF per experiment")
    parser.add_argument("--max-steps", type=int, help="cap on the episode length (default: the scenario's 1500)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    try:
        path = run(args.out, seeds=args.seeds, animate=args.animate, max_steps=args.max_steps, quiet=args.quiet)
    except ValueError as err:
        print(f"swarm-thesis: error: {err}", file=sys.stderr)
        return 2
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
