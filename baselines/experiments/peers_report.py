"""``OUT/peers.md`` from the episode lines of ``swarm-peers`` alone (:mod:`baselines.experiments.peers`).

Per condition, one row per peer and actuation: success and collision rates with Wilson 95 %
intervals, the median parked step with its bootstrap interval, the smallest clearances, the mean
snapping error and the time per control step (the behaviours' commands, plus the snapping, plus
the shield where there is one). All numbers come from :func:`swarm_env.evaluation.report.summarize`
over the lines, so the table rebuilds from the committed files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from swarm_env.evaluation.report import fmt, summarize
from swarm_env.evaluation.sweep import read_lines

#: The actuations, in the table's order, and what each means.
ACTUATIONS = {
    "motions": "the command snapped to the finite motion set (the controller through the evaluator)",
    "shield": "the same behind the shield (`swarm-eval --shield`)",
    "continuous": "the command applied as it is through the exact unicycle (the reference)",
}


class _Condition(Protocol):
    key: str
    text: str
    scenario: str


def actuation_of(line: dict[str, Any]) -> str:
    """Which actuation a line ran: ``continuous`` lines say so; the others are the evaluator's."""
    if line.get("actuation"):
        return str(line["actuation"])
    return "shield" if line.get("wrapper") == "shield" else "motions"


def _rate(summary: dict[str, Any], name: str) -> str:
    lo, hi = summary[f"{name}_ci95"]
    return f"{summary[f'{name}_count']}/{summary['episodes']} [{100 * lo:.0f}, {100 * hi:.0f}] %"


def _parked(summary: dict[str, Any]) -> str:
    text = fmt(summary["median_parked_step"])
    if summary.get("median_parked_step_ci95"):
        lo, hi = summary["median_parked_step_ci95"]
        text += f" [{fmt(lo)}, {fmt(hi)}]"
    return text


def _snap_error(lines: list[dict[str, Any]]) -> str:
    values = [line["snap_error"] for line in lines if line.get("snap_error") is not None]
    return f"{1e3 * float(np.mean(values)):.1f}" if values else "—"


def condition_table(
    lines: list[dict[str, Any]], controllers: list[str], actuations: list[str], not_run: dict[str, str]
) -> list[str]:
    """The markdown rows of one condition; ``not_run``: peer -> why it has no row here."""
    rows = [
        "| peer | actuation | success | collisions | median parked step [95 % CI] | min robot clr (m) "
        "| min obstacle clr (m) | snap error (mm) | ms/step median | ms/step p95 |",
        "|" + "---|" * 10,
    ]
    for name in controllers:
        if name in not_run:
            rows.append(f"| {name} | all | {not_run[name]} |" + " |" * 7)
            continue
        for actuation in actuations:
            chosen = [line for line in lines if line["controller"] == name and actuation_of(line) == actuation]
            if not chosen:
                continue
            s = summarize(chosen)
            rows.append(
                f"| {name} | {actuation} | {_rate(s, 'success')} | {_rate(s, 'collision')} | {_parked(s)} "
                f"| {fmt(s['min_robot_clearance'])} | {fmt(s['min_obstacle_clearance'])} | {_snap_error(chosen)} "
                f"| {fmt(s['solve_time_ms_median'])} | {fmt(s['solve_time_ms_p95'])} |"
            )
    return rows


def write_report(
    out: Path,
    chosen: list[_Condition],
    controllers: list[str],
    actuations: list[str],
    expected: dict[str, set[str]],
    not_run: dict[tuple[str, str], str],
) -> Path:
    """Write ``out/peers.md`` from ``out/<condition>.jsonl.gz``; its path.

    Args:
        out: the folder of the lines and the report.
        chosen: the conditions, in the report's order.
        controllers: the peers, in each table's order.
        actuations: the actuations, in each peer's order.
        expected: condition key -> the keys of its lines to count (a file may hold more, from a larger run).
        not_run: (condition key, peer) -> why that cell was not run.
    """
    text = [
        "# navground's behaviours on our layouts: snapped to the motions, shielded, continuous",
        "",
        "Written by `swarm-peers` from the episode lines in this folder (navground 0.7.0, `baselines.peers`). "
        "Rates are episodes, `k/n [95 % Wilson interval]`; a success parks every robot with no collision. "
        "Actuations:",
        "",
        *(f"- `{name}`: {ACTUATIONS[name]};" for name in actuations),
        "",
        "The snapping rule (`baselines.peers.snap`): the motion whose one-step position is nearest the position "
        "the command reaches in one step, ties to spinning; the snap error is the mean distance between the two "
        "over robot-steps. ms/step: wall time of one control step on a shared machine (the behaviours' commands "
        "for the whole team, plus the snapping, plus the shield where there is one), not the env's step.",
    ]
    for condition in chosen:
        keys = expected[condition.key]
        lines = [line for line in read_lines(out / f"{condition.key}.jsonl.gz") if line["key"] in keys]
        if not lines:
            continue
        skipped = {peer: why for (key, peer), why in not_run.items() if key == condition.key}
        text += ["", f"## {condition.text}", "", f"`{condition.scenario}`", ""]
        text += condition_table(lines, controllers, actuations, skipped)
    path = out / "peers.md"
    path.write_text("\n".join(text) + "\n")
    return path
