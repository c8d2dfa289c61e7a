"""``swarm-thesis``: rerun the seed's four experiments (its figures 3-6) on the thesis scenario.

Each controller runs with the disturbance the seed pairs it with (SPEC section 6), on our
thesis layout (``--seeds`` disturbance seeds; one for the undisturbed experiments, which are
deterministic) and on ``--layouts`` generated thesis-like layouts (the seed's robots, obstacles
drawn near their paths, one seed each), because the seed does not publish its obstacles and one
layout of ours cannot stand for its figures. Every episode is one task of the sweep runner
(:mod:`swarm_env.evaluation.sweep`, a process pool of ``--workers``), appended to
``DIR/episodes.jsonl.gz`` as it ends, so ``--resume`` continues a stopped run, or rebuilds every
file from the lines alone when they hold every episode. Writes ``DIR/thesis.md`` (our outcome
with Wilson 95 % intervals beside the seed's stated one), ``DIR/<experiment>.json`` and
``DIR/<experiment>_layouts.json`` (swarm-eval/1), ``DIR/<experiment>.png`` (seed 0 on the thesis
layout), ``DIR/layouts.png`` and ``DIR/runs.jsonl`` (how long each invocation took); ``--animate``
adds ``DIR/<experiment>.gif``. ``DIR`` is ``results/thesis`` unless ``--out`` says otherwise::

    swarm-thesis                      # the committed results/thesis, from scratch (about 7 minutes on 2 cores)
    swarm-thesis --resume             # the same files from the committed episode lines
    python -m baselines.experiments.thesis --out /tmp/t --seeds 5 --layouts 5 --max-steps 30
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from baselines.experiments.seed_experiments import BEYOND, DEPARTURES, EXPERIMENTS, Experiment, verdict
from swarm_env.evaluation.registry import make_controller
from swarm_env.evaluation.report import build_result, solver_limit_steps
from swarm_env.evaluation.runner import describe_disturbance, run_episode
from swarm_env.evaluation.stats import format_rate
from swarm_env.evaluation.sweep import EpisodeTask, default_workers, read_lines, run_sweep
from swarm_env.scenario import Scenario, expand_scenarios, load_scenario

#: Where the committed results lie (relative to the repository root, where the command runs).
DEFAULT_OUT = Path("results/thesis")
#: Generated layouts of the tube experiment by default: its episodes cost ~5 ms a step (a
#: switching MPC's ~1 ms), so 100 full-length ones alone take ~6 CPU-minutes on an idle core.
TUBE_LAYOUTS = 20
#: Longest episodes first, so the pool's last tasks are short and both workers finish together.
_RUN_ORDER = ("tube", "robust", "stochastic", "distributed", "nominal", "cbf")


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


def layout_group(layouts: int) -> str:
    """The generator name of ``layouts`` thesis-like layouts (``thesis_like:seed=0..L-1``)."""
    return f"thesis_like:seed=0..{layouts - 1}"


def experiment_tasks(exp: Experiment, seeds: int, layouts: int, max_steps: int | None) -> list[EpisodeTask]:
    """The episodes of one experiment: the thesis layout over its seeds, then the generated layouts (seed 0)."""
    thesis = [
        EpisodeTask(exp.controller, "thesis", "thesis", seed, dict(exp.settings), dict(exp.disturbance), max_steps)
        for seed in range(seeds if exp.disturbed else 1)
    ]
    group = layout_group(layouts)
    generated = [
        EpisodeTask(exp.controller, name, group, 0, dict(exp.settings), dict(exp.disturbance), max_steps)
        for name in (expand_scenarios(group) if layouts else [])
    ]
    return thesis + generated


def run(
    out: Path,
    seeds: int = 100,
    layouts: int = 100,
    animate: bool = False,
    max_steps: int | None = None,
    quiet: bool = False,
    workers: int | None = None,
    resume: bool = False,
    tube_layouts: int | None = TUBE_LAYOUTS,
) -> Path:
    """Run the four experiments through the sweep runner; write JSON, figures and ``thesis.md`` into ``out``.

    Args:
        tube_layouts: generated layouts of the tube experiment, at most ``layouts`` (``None``: ``layouts``); its
            episodes cost about 5 ms a step, five times a switching MPC's.

    Raises:
        ValueError: a bad count, or a results file the sweep runner refuses.
    """
    tube_layouts = layouts if tube_layouts is None else tube_layouts
    for name, value, low in (("seeds", seeds, 1), ("layouts", layouts, 0), ("tube_layouts", tube_layouts, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
    tube_layouts = min(tube_layouts, layouts)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "episodes.jsonl.gz"
    if results.exists() and not resume:
        results.unlink()  # a fresh run replaces the whole folder's results; --resume keeps them
    started, load = time.perf_counter(), os.getloadavg()[0]
    experiments = EXPERIMENTS + BEYOND
    counts = {e.key: tube_layouts if e.controller == "tube" else layouts for e in experiments}
    order = sorted(experiments, key=lambda e: _RUN_ORDER.index(e.controller))
    tasks = [t for e in order for t in experiment_tasks(e, seeds, counts[e.key], max_steps)]
    before = len({line["key"] for line in read_lines(results)} & {t.key for t in tasks})
    progress = False if quiet else None
    swept = run_sweep(tasks, workers=workers, results=results, resume=True, show_progress=progress)
    lines = {line["key"]: line for line in swept}
    sweep_seconds = time.perf_counter() - started
    rows = [
        _write_experiment(out, e, experiment_tasks(e, seeds, counts[e.key], max_steps), lines, animate)
        for e in experiments
    ]
    entry = {"episodes_run": len(tasks) - before, "resumed": before, "sweep_seconds": round(sweep_seconds, 1)}
    entry.update(workers=workers or default_workers(), load=[round(x, 2) for x in (load, os.getloadavg()[0])])
    context = {
        "runs": _log_run(out / "runs.jsonl", entry, resume),
        "total": time.perf_counter() - started,
        "sweep": sweep_seconds,
        "episodes": len(tasks),
        "workers": workers,
        "max_steps": max_steps,
        "scenario_max_steps": load_scenario("thesis").max_steps,
        "layouts": layouts,
        "tube_layouts": tube_layouts,
    }
    if layouts:
        plot_layouts(out / "layouts.png", expand_scenarios(layout_group(min(layouts, 5))))
    path = out / "thesis.md"
    path.write_text(_report(rows, context))
    return path


def _log_run(log: Path, entry: dict[str, Any], resume: bool) -> list[dict[str, Any]]:
    """Append this invocation to ``runs.jsonl`` (a resumed run still says how long each part took); all its lines."""
    if not resume and log.exists():
        log.unlink()
    with log.open("a") as handle:
        handle.write(json.dumps(entry) + "\n")
    return [json.loads(text) for text in log.read_text().splitlines()]


def _write_experiment(
    out: Path, exp: Experiment, tasks: list[EpisodeTask], lines: dict[str, dict[str, Any]], animate: bool
) -> tuple[Experiment, Scenario, list[dict[str, Any]]]:
    """The two JSON files (thesis layout, generated layouts) and the seed-0 figure of one experiment."""
    from swarm_env.evaluation.plots import animate_episode, plot_episode

    scenario = load_scenario("thesis").with_overrides(**exp.disturbance)
    controller = make_controller(exp.controller, scenario, **exp.settings)
    results = []
    for suffix, group in (("", "thesis"), ("_layouts", None)):
        chosen = [t for t in tasks if (t.group == "thesis") == (group == "thesis")]
        if not chosen:
            continue
        # the group comes from the task: a line resumed from a run with more layouts keeps its old label
        records = [{**lines[t.key], "group": t.group} for t in chosen]
        result = build_result(
            controller.name, chosen[0].group, describe_disturbance(scenario), controller.settings_dict, records
        )
        result["experiment"] = {
            "figure": exp.figure,
            "seed_outcome": exp.seed_outcome,
            "verdict": verdict(exp, result["summary"]),
            "max_steps": tasks[0].max_steps,
        }
        (out / f"{exp.key}{suffix}.json").write_text(json.dumps(result, indent=2) + "\n")
        results.append(result)
    # the figure reruns seed 0 here: the same task gives the same bits in any process
    episode = run_episode(controller, scenario, 0, max_steps=tasks[0].max_steps)
    title = f"Fig. {exp.figure}: {exp.controller} MPC" if exp.figure else f"Beyond the seed: {exp.controller}"
    plot_episode(episode, scenario, out / f"{exp.key}.png", title=title)
    if animate:
        animate_episode(episode, scenario, out / f"{exp.key}.gif", title=title)
    return exp, scenario, results


def plot_layouts(path: Path, names: list[str]) -> Path:
    """The first generated layouts side by side: straight start-goal paths, starts, goals, obstacles."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    fig = Figure(figsize=(2.6 * len(names), 2.9), layout="constrained")
    for ax, name in zip(fig.subplots(1, len(names), squeeze=False)[0], names, strict=True):
        sc = load_scenario(name)
        for i, (start, goal) in enumerate(zip(sc.starts, sc.goals, strict=True)):
            colour = f"C{i}"
            ax.plot([start[0], goal[0]], [start[1], goal[1]], ":", color=colour, lw=1)
            ax.plot(*start[:2], "o", color=colour, ms=5)
            ax.plot(*goal, "s", color=colour, ms=5)
        for c, r in zip(sc.obstacle_centers, sc.obstacle_radii, strict=True):
            ax.add_patch(Circle(c, r, color="tab:blue", alpha=0.8))
        ax.set_xlim(sc.arena[0], sc.arena[1])
        ax.set_ylim(sc.arena[2], sc.arena[3])
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=6)
    fig.savefig(path, dpi=100)
    return path


def _row(exp: Experiment, scenario: Scenario, result: dict[str, Any]) -> str:
    s = result["summary"]
    n = s["episodes"]
    e0 = result["episodes"][0]
    parked = _fmt(s["median_parked_step"])
    if s.get("median_parked_step_ci95"):
        parked += " [{}, {}]".format(*(_fmt(v) for v in s["median_parked_step_ci95"]))
    layouts = "thesis (ours)" if result["scenario"] == "thesis" else f"`{result['scenario']}`"
    dist = ", ".join(f"{d:.3f}" for d in e0["final_distance"])
    return (
        f"| {exp.figure or 'beyond'} | {exp.controller} | {_describe_disturbance(scenario)} | {layouts} "
        f"| {format_rate(s['success_count'], n)} | {format_rate(s['collision_count'], n)} | {parked} "
        f"| {n - s['parked_count']} | {dist} | {_fmt(s['min_robot_clearance'])} | {_fmt(s['min_obstacle_clearance'])} "
        f"| {s['fallbacks']} | {solver_limit_steps(s)} | {_fmt(s['solve_time_ms_median'])} / "
        f"{_fmt(s['solve_time_ms_p95'])} | {exp.seed_outcome} | {result['experiment']['verdict']} |"
    )


def _report(rows: list[tuple[Experiment, Scenario, list[dict[str, Any]]]], context: dict[str, Any]) -> str:
    cap = context["max_steps"]
    workers = context["workers"] or default_workers()
    capped = (
        f"**Episodes capped at {cap} steps (`--max-steps {cap}`; the scenario allows {context['scenario_max_steps']})"
        ": an episode that ran to the cap was cut short, not failed for good.**"
        if cap is not None
        else f"No `--max-steps` cap: every episode ran to the scenario's {context['scenario_max_steps']} steps "
        "or until every robot parked."
    )
    lines = [
        "# The seed's experiments on the thesis scenario and on generated thesis-like layouts",
        "",
        f"Generated by `swarm-thesis` on {datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {platform.machine()}, Python "
        f"{platform.python_version()}, {workers} workers, {context['episodes']} episodes. Wall time of the sweep: "
        + _timing(context["runs"])
        + f"; this invocation {context['total']:.0f} s in all (with the seed-0 figures).",
        "",
        _coverage(context),
        "",
        "![the first generated layouts: circles starts, squares goals, dotted the straight paths](layouts.png)",
        "",
        "Success: every robot parked (|p - goal| <= 0.05 m) with no collision. Rates are `k/n` with the Wilson 95 % "
        "interval and the episode count. Layouts: our thesis layout (the undisturbed experiments are deterministic: "
        "one episode; the disturbed ones over disturbance seeds 0..n-1) or `thesis_like:seed=0..L-1`, the seed's "
        "robots, starts and goals with two obstacles of radius 0.15 m drawn within 0.2 m of their straight paths "
        "(one disturbance seed, 0, per layout). Parked step: median over the episodes that parked, bootstrap 95 % "
        "interval. 'At cap': episodes that ended at the step limit without every robot parked. 'Solver limit "
        "steps': control steps where the branch-and-bound hit its node budget or its time guard and returned its best "
        "plan so far. "
        "Final distances are those of the first episode; clearances are minima over the episodes.",
        "",
        "Solve times are wall-clock on the shared machine. The switching MPCs' search has a budget of `node_limit` "
        "nodes per step (a count: outcomes do not depend on the machine's load) and a 10 s wall-clock guard "
        "(`time_limit`); where either was hit ('solver limit steps') the plan was the best found so far.",
        "",
        capped,
        "",
        "**Verdict rule.** The seed says the robots reach their goals (figs. 3, 5, 6) or fail to (fig. 4). A claim of "
        "reaching *agrees* when the success rate's whole Wilson 95 % interval lies above 50 %, *differs* when it "
        "lies below 50 %, and is *undecided* when it contains 50 % (so one deterministic episode is never enough to "
        "decide); a claim of failing is judged the other way round. Collisions, where any, are added to the verdict.",
        "",
        "| fig. | controller | disturbance | layouts | success | collisions | parked step [95 % CI] | at cap "
        "| final distance, first episode (m) | min robot clr (m) | min obstacle clr (m) | fallbacks "
        "| solver limit steps | solve median / p95 (ms) | seed's outcome | ours |",
        "|" + "---|" * 16,
    ]
    notes = []
    for exp, scenario, results in rows:
        for result in results:
            lines.append(_row(exp, scenario, result))
        notes += _notes(exp, results)
    lines += ["", "Notes:", "", *notes, "", "## Departures from the seed", ""]
    lines += [f"- {text}" for text in DEPARTURES]
    lines += ["", "Settings of each run are in its JSON (`settings`); figures show seed 0 on the thesis layout."]
    return "\n".join(lines) + "\n"


def _timing(runs: list[dict[str, Any]]) -> str:
    """How long the sweep took, over the invocations that ran it (a stopped run resumed is several)."""
    parts = [
        f"{r['episodes_run']} episodes in {r['sweep_seconds']:.0f} s ({r['workers']} workers, load average "
        f"{r['load'][0]:.1f} to {r['load'][1]:.1f} on a machine shared with other jobs)"
        for r in runs
        if r["episodes_run"]
    ]
    unlogged = runs[0].get("resumed", 0)
    if unlogged:  # an interrupted run before the log existed
        parts.insert(0, f"{unlogged} episodes resumed from an earlier run whose time was not logged")
    total = sum(r["sweep_seconds"] for r in runs if r["episodes_run"])
    return f"{total:.0f} s: " + "; ".join(parts) if parts else "0 s (every episode resumed)"


def _coverage(context: dict[str, Any]) -> str:
    """Where the run falls short of 100 generated layouts per experiment, said in bold."""
    if context["tube_layouts"] >= context["layouts"]:
        return f"Every experiment ran on {context['layouts']} generated layouts."
    return (
        f"**The tube experiment ran on {context['tube_layouts']} of the {context['layouts']} generated layouts** "
        "(`--tube-layouts`, default 20): its episodes cost about 5 ms a step against the switching MPCs' 1 ms, "
        f"so all {context['layouts']} at full length would alone take about 6 CPU-minutes; its interval is wider."
    )


def _notes(exp: Experiment, results: list[dict[str, Any]]) -> list[str]:
    """The report's notes on one experiment: design bounds and where we differ from the seed."""
    notes = []
    for result in results:
        s, e0, where = result["summary"], result["episodes"][0], result["scenario"]
        if exp.controller == "stochastic":
            notes.append(
                f"- Stochastic MPC on {where}: empirical per-robot-step polytope-constraint violation rate "
                f"{s['constraint_violation_rate']:.4f} against epsilon = {result['settings'].get('epsilon', 0.1)}; "
                "this rate averages over every robot-step and cannot fail, see `swarm-calibrate` for a test that can."
            )
        if exp.controller == "tube" and "tube_radius" in e0:
            worst = max(e.get("max_reference_error") or 0.0 for e in result["episodes"])
            notes.append(
                f"- Tube MPC on {where}: R_M = {e0['tube_radius']} m; largest robot-to-reference distance over the "
                f"episodes {worst:.4f} m (must stay <= R_M)."
            )
    if exp.our_changes:
        notes.append(f"- Fig. {exp.figure} ({exp.controller}) differs from the seed's formulation: {exp.our_changes}")
    return notes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="swarm-thesis", description="Rerun the seed's four experiments (figs. 3-6).")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)")
    parser.add_argument(
        "--seeds", type=int, default=100, help="seeds of the disturbed experiments on the thesis layout (default: 100)"
    )
    parser.add_argument(
        "--layouts",
        type=int,
        default=100,
        help="generated thesis-like layouts per experiment, 0 for none (default: 100)",
    )
    parser.add_argument(
        "--tube-layouts",
        type=int,
        default=TUBE_LAYOUTS,
        help=f"generated layouts of the tube (default: {TUBE_LAYOUTS})",
    )
    parser.add_argument("--workers", type=int, help="processes of the sweep (default: every core)")
    parser.add_argument(
        "--resume", action="store_true", help="continue from DIR/episodes.jsonl.gz (default: a fresh run replaces it)"
    )
    parser.add_argument("--animate", action="store_true", help="also write an animated GIF per experiment")
    parser.add_argument("--max-steps", type=int, help="cap on the episode length, flagged in thesis.md (default: 1500)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1, got {args.max_steps}")
    try:
        path = run(
            args.out,
            seeds=args.seeds,
            layouts=args.layouts,
            animate=args.animate,
            max_steps=args.max_steps,
            quiet=args.quiet,
            workers=args.workers,
            resume=args.resume,
            tube_layouts=args.tube_layouts,
        )
    except ValueError as err:
        print(f"swarm-thesis: error: {err}", file=sys.stderr)
        return 2
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
