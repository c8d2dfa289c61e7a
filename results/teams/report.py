"""The tables of ``results/teams/teams.md``, from the episode lines in this folder alone.

Per controller and team size: success and collisions with Wilson 95 % intervals and the
episode count, whether the success rate differs from ``distributed``'s on the same layouts
(:func:`swarm_env.evaluation.stats.rates_differ`), the median parked step with its bootstrap
interval, the robots parked at the end, and the time per team step; across the DAgger training
seeds, the IQM of the per-run success rates with its stratified-bootstrap 95 % interval
(:func:`train.multirun.iqm_interval`), per size and over both. Run from the repository root::

    python results/teams/report.py
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from swarm_env.evaluation.report import summarize  # noqa: E402
from swarm_env.evaluation.stats import format_rate, rates_differ  # noqa: E402
from swarm_env.evaluation.sweep import read_lines  # noqa: E402
from swarm_env.scenario import load_scenario  # noqa: E402
from train.multirun import BOOTSTRAP_REPS, iqm_interval  # noqa: E402

HERE = Path(__file__).resolve().parent
SIZES = (12, 24)
PEER = "distributed"


def lines() -> list[dict[str, Any]]:
    """Every episode line of the ``*.jsonl.gz`` files here."""
    return [line for path in sorted(HERE.glob("*.jsonl.gz")) for line in read_lines(path)]


def label(controller: str) -> str:
    """``maskable-ppo:results/dagger/seed0/model.zip`` -> ``DAgger seed0``; other names unchanged."""
    if controller.startswith("maskable-ppo:"):
        run = Path(controller.partition(":")[2]).parent
        return f"DAgger {run.name}" if run.parent.name == "dagger" else f"DAgger {run.parent.name}/{run.name}"
    return controller


def by_cell(found: list[dict[str, Any]]) -> dict[tuple[str, int], list[dict[str, Any]]]:
    """Lines by (controller, N), each list ordered by layout."""
    cells: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for line in found:
        n = load_scenario(line["scenario"]).n_robots
        cells.setdefault((line["controller"], n), []).append(line)
    return {key: sorted(value, key=lambda r: r["scenario"]) for key, value in cells.items()}


def rows(cells: dict[tuple[str, int], list[dict[str, Any]]]) -> str:
    """The per-controller table."""
    tolerance = load_scenario("thesis").goal_tolerance
    out = [
        "| controller | N | layouts | step cap | success [95 % CI] | differs from distributed | "
        "collisions [95 % CI] | median parked step [95 % CI] | robots parked | median / p95 step (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in SIZES:
        peer = cells.get((PEER, n), [])
        names = sorted({c for c, size in cells if size == n}, key=lambda c: (c == PEER, c))
        for name in names:
            records = cells[(name, n)]
            s = summarize(records)
            k, m = s["success_count"], s["episodes"]
            if name == PEER:
                verdict = "—"
            elif [r["scenario"] for r in records] != [r["scenario"] for r in peer]:
                verdict = "not the same layouts"
            else:
                kp = sum(r["success"] for r in peer)
                verdict = "yes" if rates_differ(k, m, kp, len(peer)) else "no"
            parked_step = s["median_parked_step"]
            interval = s["median_parked_step_ci95"]
            step_text = "—" if parked_step is None else f"{parked_step:.0f}"
            if interval:
                step_text += f" [{interval[0]:.0f}, {interval[1]:.0f}]"
            parked = np.mean([np.mean(np.asarray(r["final_distance"]) <= tolerance) for r in records])
            caps = sorted({r["max_steps"] for r in records})
            out.append(
                f"| {label(name)} | {n} | {m} | {', '.join(map(str, caps))} | {format_rate(k, m)} | {verdict} | "
                f"{format_rate(s['collision_count'], m)} | {step_text} | {100 * parked:.0f} % | "
                f"{s['solve_time_ms_median']:.2f} / {s['solve_time_ms_p95']:.2f} |"
            )
    return "\n".join(out) + "\n"


def iqm_rows(cells: dict[tuple[str, int], list[dict[str, Any]]], runs: list[str]) -> str:
    """IQM of the runs' success rates, per team size and over both, with stratified-bootstrap intervals."""
    sizes = [n for n in SIZES if all((run, n) in cells for run in runs)]
    if not runs or not sizes:
        return ""
    scores = np.array([[np.mean([r["success"] for r in cells[(run, n)]]) for n in sizes] for run in runs])
    out = [
        f"Success across the {len(runs)} training seeds ({', '.join(label(r) for r in runs)}): IQM "
        f"[stratified bootstrap 95 %, {BOOTSTRAP_REPS} resamples]",
        "",
        "| team size | per run | IQM of success |",
        "|---|---|---|",
    ]
    for j, n in enumerate(sizes):
        per_run = ", ".join(f"{x:.2f}" for x in scores[:, j])
        out.append(f"| N = {n} | {per_run} | " + "{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(scores[:, [j]])) + " |")
    out.append("| both sizes | — | " + "{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(scores)) + " |")
    return "\n".join(out) + "\n"


def main() -> int:
    """Write ``teams.md`` here and print it."""
    cells = by_cell(lines())
    runs = sorted({c for c, _ in cells if c.startswith("maskable-ppo:results/dagger/seed")}, key=lambda c: label(c))
    text = (
        "# Learned teams of 12 and 24 robots beside distributed\n\n"
        "Written by `python results/teams/report.py` from the episode lines in this folder. Layouts "
        "`random:N=<N>,obstacles=<N/6>,seed=2000000000..2000000019` (the generator's default arena), "
        "no disturbance, one episode per layout. *Differs*: non-overlapping Wilson intervals or a "
        "two-proportion test below 0.05 against distributed on the same layouts. The median parked step "
        "is over the episodes that parked (a policy that parks only the easier layouts looks faster). "
        "Step times: wall-clock per team step on the 2-core machine shared with other jobs "
        "(`policy_team_step.json` gives CPU time on quieter cores). With three runs the IQM is their mean "
        "(a quarter of three runs trims none).\n\n" + rows(cells) + "\n" + iqm_rows(cells, runs)
    )
    (HERE / "teams.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
