"""Teams of 12, 24, 48 and 96 robots (SPEC 12): the centralised nominal MPC, ``distributed``, ``cbf``.

Layouts: ``random:N=<N>,obstacles=<N/6>,seed=0..19``, the generator's default arena (16 m at
``N = 96``, six robots per 16 square metres at every size), one episode per layout through the
shared sweep runner (``swarm_env.evaluation.sweep``), no disturbance. Every episode is capped
(:data:`PLAN`): success means every robot parked within the cap, and the table also gives the
robots parked at the end. The centralised engine at ``N = 48, 96`` takes 50-200 ms per step, so
it runs fewer layouts for fewer steps: its rows are flagged and measure the step time, not the
outcome. Step times are per team step (``Controller.act``), pooled over every step of every
episode; the p95 budget is ``T = 100 ms``.

Resumable: one JSON line per episode appended to ``--results`` (default
``OUT/<controllers>.jsonl.gz``, one file per invocation); the table ``OUT/scaling.md`` and the
figure ``OUT/scaling.png`` come from every ``*.jsonl.gz`` in ``OUT`` and the CPU-time check
``OUT/cpu.json``. ``OUT`` is ``results/scaling`` unless ``--out`` says otherwise. Run from the
repository root::

    python -m benchmarks.scaling [--controllers distributed,cbf,nominal] [--workers 2]
    python -m benchmarks.scaling --report-only   # table and plot from the lines already there
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarm_env.evaluation.registry import make_controller  # noqa: E402
from swarm_env.evaluation.report import summarize  # noqa: E402
from swarm_env.evaluation.runner import run_episode  # noqa: E402
from swarm_env.evaluation.sweep import grid, read_lines, run_sweep  # noqa: E402
from swarm_env.scenario import load_scenario  # noqa: E402

SIZES = (12, 24, 48, 96)
CONTROLLERS = ("nominal", "distributed", "cbf")
BUDGET_MS = 100.0
#: The committed results, beside this benchmark in the repository.
OUT = Path(__file__).resolve().parent.parent / "results" / "scaling"
#: (controller, N) -> (layouts, step cap); the default is :data:`DEFAULT_RUN`.
PLAN: dict[tuple[str, int], tuple[int, int]] = {("nominal", 48): (5, 200), ("nominal", 96): (3, 100)}
DEFAULT_RUN = (20, 600)
#: Teams small enough to run to the scenario's own 1500 steps too: outcomes without the cap.
LONG_SIZES, LONG_CAP = (12, 24), 1500
HEADER = """# Teams of 12 to 96 robots

Written by `python -m benchmarks.scaling` from the sweep lines in this folder (SPEC 12).
Layouts `random:N=<N>,obstacles=<N/6>,seed=0..19` (default arena, 16 m at N = 96), no
disturbance, one episode per layout, **each episode capped** at the step cap below (success:
every robot parked within it; *robots parked*: the mean share parked at the end). Step times
are wall-clock per team step (`Controller.act`) over every step of every episode, on 2 shared
cores; the last column is one layout's p95 CPU time (`time.process_time`) and wall time for the
first 150 steps, measured apart: the gap between them is the load of the machine.

"""


def scenario_names(n: int, layouts: int) -> list[str]:
    """The generated layouts of a team of ``n``: one obstacle per six robots, seeds ``0..layouts-1``."""
    return [f"random:N={n},obstacles={n // 6},seed={seed}" for seed in range(layouts)]


def cells() -> list[tuple[str, int, int, int]]:
    """Every (controller, N, layouts, step cap) of the study, in running order."""
    capped = [(name, n, *PLAN.get((name, n), DEFAULT_RUN)) for n in SIZES for name in CONTROLLERS]
    return capped + [(name, n, DEFAULT_RUN[0], LONG_CAP) for n in LONG_SIZES for name in CONTROLLERS]


def run(controllers: list[str], workers: int, results: Path, out: Path) -> None:
    """Run every cell of ``controllers`` not yet in ``out``'s lines, capped runs first, smallest teams first."""
    have = {line["key"] for line in read_folder(out)}
    for name, n, layouts, cap in cells():
        if name not in controllers:
            continue
        tasks = grid([name], [(f"N={n}", scenario_names(n, layouts))], [0], lambda _c: {}, {}, cap)
        todo = [task for task in tasks if task.key not in have]
        print(f"{name} N={n}: {layouts} layouts x {cap} steps, {len(todo)} to run", flush=True)
        if todo:
            run_sweep(todo, workers=workers, results=results, resume=True, show_progress=False)


def read_folder(out: Path) -> list[dict[str, Any]]:
    """Every line of the results files (``*.jsonl``, ``*.jsonl.gz``) in ``out``."""
    paths = sorted([*out.glob("*.jsonl"), *out.glob("*.jsonl.gz")])
    return [line for path in paths for line in read_lines(path)]


def cpu_check(controllers: list[str], steps: int, path: Path) -> None:
    """CPU time per team step (``time.process_time``) on layout 0 of every size, into ``path``.

    The sweep's step times are wall-clock, and the machine they ran on is shared: this says how
    much of a step is the controller's own work.
    """
    found = _read_cpu(path)
    for n in SIZES:
        for name in controllers:
            cap = min(steps, PLAN.get((name, n), DEFAULT_RUN)[1])
            scenario = load_scenario(scenario_names(n, 1)[0])
            controller = make_controller(name, scenario)
            cpu: list[float] = []
            plan = controller.plan

            def timed(poses: np.ndarray, plan: Any = plan, cpu: list[float] = cpu) -> Any:
                start = time.process_time()
                out = plan(poses)
                cpu.append(1e3 * (time.process_time() - start))
                return out

            controller.plan = timed
            run_episode(controller, scenario, 0, max_steps=cap)
            wall = controller.stats.solve_times_ms
            found[f"{name}/{n}"] = {
                "steps": len(cpu),
                "cpu_p95": float(np.percentile(cpu, 95)),
                "wall_p95": float(np.percentile(wall, 95)),
            }
            path.write_text(json.dumps(found, indent=1))
            print(f"cpu check {name} N={n}: {found[f'{name}/{n}']}", flush=True)


def _read_cpu(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text()) if path.exists() else {}


def rows(lines: list[dict[str, Any]], cpu: dict[str, Any]) -> list[dict[str, Any]]:
    """One summary per (controller, N) from the sweep lines, with the plan's cap and the robots parked."""
    tolerance = load_scenario("thesis").goal_tolerance
    out = []
    order = sorted(cells(), key=lambda c: (c[3] == LONG_CAP, CONTROLLERS.index(c[0]), c[1]))
    for name, n, _layouts, cap in order:
        records = [r for r in lines if r["controller"] == name and r["group"] == f"N={n}" and r["max_steps"] == cap]
        if not records:
            continue
        parked = np.mean([np.mean(np.asarray(r["final_distance"]) <= tolerance) for r in records])
        check = cpu.get(f"{name}/{n}", {}) if cap != LONG_CAP else {}
        cell = {"controller": name, "N": n, "cap": cap, "reduced": (name, n) in PLAN and cap != LONG_CAP}
        out.append(
            cell
            | summarize(records)
            | {"parked": parked, "cpu_p95": check.get("cpu_p95"), "cpu_wall_p95": check.get("wall_p95")}
        )
    return out


def _pct(rate: float, interval: list[float], count: int, n: int) -> str:
    return f"{100 * rate:.0f} % [{100 * interval[0]:.0f}, {100 * interval[1]:.0f}] ({count}/{n})"


def table(summaries: list[dict[str, Any]]) -> str:
    """The Markdown table of ``scaling.md``."""
    head = (
        "| controller | N | layouts | step cap | success [95 % CI] | collision [95 % CI] | robots parked | "
        "median step (ms) | p95 step (ms) | max step (ms) | time-limit steps | p95 CPU / wall, layout 0 (ms) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    body = []
    for s in summaries:
        n_ep = s["episodes"]
        flag = " (fewer layouts and steps: step time only)" if s["reduced"] else ""
        body.append(
            f"| {s['controller']}{flag} | {s['N']} | {n_ep} | {s['cap']} | "
            f"{_pct(s['success_rate'], s['success_ci95'], s['success_count'], n_ep)} | "
            f"{_pct(s['collision_rate'], s['collision_ci95'], s['collision_count'], n_ep)} | "
            f"{100 * s['parked']:.0f} % | {s['solve_time_ms_median']:.1f} | {s['solve_time_ms_p95']:.1f} | "
            f"{s['solve_time_ms_max']:.0f} | {s['time_limit_steps']} | {_cpu(s)} |"
        )
    return head + "\n".join(body) + "\n"


def _cpu(summary: dict[str, Any]) -> str:
    if summary["cpu_p95"] is None:
        return "not measured"
    return f"{summary['cpu_p95']:.1f} / {summary['cpu_wall_p95']:.1f}"


def plot(summaries: list[dict[str, Any]], path: Path) -> None:
    """Against N, one colour per controller: p95 step time (wall, and CPU dashed), success, robots parked."""
    fig, (ax_t, ax_s, ax_p) = plt.subplots(1, 3, figsize=(14, 4))
    for name in CONTROLLERS:
        capped = [s for s in summaries if s["controller"] == name and s["cap"] != LONG_CAP]
        if not capped:
            continue
        n = [s["N"] for s in capped]
        (line,) = ax_t.plot(n, [s["solve_time_ms_p95"] for s in capped], "o-", label=f"{name} (wall)")
        colour = line.get_color()
        cpu = [(s["N"], s["cpu_p95"]) for s in capped if s["cpu_p95"] is not None]
        if cpu:
            ax_t.plot(*zip(*cpu, strict=True), "x--", color=colour, label=f"{name} (CPU, layout 0)")
        for s in capped:
            if s["reduced"]:
                ax_t.plot(s["N"], s["solve_time_ms_p95"], "o", mfc="white", color=colour)
        full = [s for s in capped if not s["reduced"]]
        for cells, marker, label in ((full, "o-", f"{name}, cap 600"), (_long(summaries, name), "s:", "cap 1500")):
            if not cells:
                continue
            rate = np.array([s["success_rate"] for s in cells])
            ci = np.array([s["success_ci95"] for s in cells]).reshape(-1, 2)
            ax_s.errorbar(
                [s["N"] for s in cells], 100 * rate, yerr=100 * np.abs(ci.T - rate), fmt=marker, capsize=3,
                color=colour, label=label,
            )  # fmt: skip
        ax_p.plot([s["N"] for s in full], [100 * s["parked"] for s in full], "o-", color=colour, label=name)
    ax_t.axhline(BUDGET_MS, color="grey", ls="--", lw=1, label="T = 100 ms")
    ax_t.set(yscale="log", ylabel="p95 step time (ms)")
    ax_s.set(ylabel="success: all parked within the cap (%)", ylim=(-5, 105))
    ax_p.set(ylabel="robots parked at step 600 (%)", ylim=(-5, 105))
    for ax in (ax_t, ax_s, ax_p):
        ax.set(xscale="log", xlabel="robots N", xticks=SIZES)
        ax.set_xticklabels([str(n) for n in SIZES])
        ax.minorticks_off()
        ax.legend(fontsize=7)
    ax_t.set_title("hollow: nominal, fewer layouts and steps", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _long(summaries: list[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    return [s for s in summaries if s["controller"] == name and s["cap"] == LONG_CAP]


def main(argv: list[str] | None = None) -> int:
    """Run the cells not yet in the results (unless ``--report-only``), then write the table and the figure."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.scaling", description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma list of controllers to run")
    parser.add_argument("--workers", type=int, default=2, help="episodes in parallel")
    parser.add_argument("--out", type=Path, default=OUT, help="folder of the lines, cpu.json and the report")
    parser.add_argument(
        "--results", type=Path, default=None, help="sweep lines (resumable; default OUT/<controllers>.jsonl.gz)"
    )
    parser.add_argument("--report-only", action="store_true", help="only write the table and the plot")
    parser.add_argument("--cpu-steps", type=int, default=150, help="steps of the CPU-time check (0: skip it)")
    args = parser.parse_args(argv)
    controllers = [c for c in args.controllers.split(",") if c]
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        # One file per invocation: concurrent invocations never append to the same file.
        results = args.results or out / f"{'_'.join(controllers)}.jsonl.gz"
        run(controllers, args.workers, results, out)
        if args.cpu_steps:
            cpu_check(controllers, args.cpu_steps, out / "cpu.json")
    summaries = rows(read_folder(out), _read_cpu(out / "cpu.json"))
    text = table(summaries)
    (out / "scaling.md").write_text(HEADER + text)
    plot(summaries, out / "scaling.png")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
