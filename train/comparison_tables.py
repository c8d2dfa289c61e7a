"""The tables of ``swarm-comparison`` (``results/comparison/COMPARISON.md``), from the episode lines alone.

Per condition, one row per controller: success and episodes with a collision, each a rate with
its Wilson 95 % interval and episode count (:func:`swarm_env.evaluation.stats.format_rate`);
whether each differs from the condition's reference (:func:`swarm_env.evaluation.stats.rates_differ`):
at N = 3 the best MPC row (most successes, then fewest collisions), at N = 12 and 24
``distributed``; the time per control step (median, p95, wall clock); the training cost from the
run's ``settings.json`` (wall time, robot-steps; a fine-tuned run adds the run it started from).
Across the training seeds of a group, the IQM of the per-run rates with its stratified-bootstrap
95 % interval (:func:`train.multirun.iqm_interval`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.stats import format_rate, rates_differ, wilson_interval
from train.comparison_sizes import CONDITIONS, Row, cell_lines
from train.multirun import BOOTSTRAP_REPS, iqm_interval

#: The team conditions' reference row.
PEER = "distributed"


def summary(lines: list[dict[str, Any]]) -> dict[str, Any]:
    """Episodes, successes, episodes with a collision, and the median / p95 of the step times of one cell."""
    steps = np.concatenate([line["step_solve_ms"] for line in lines]) if lines else np.zeros(0)
    return {
        "n": len(lines),
        "success": sum(bool(line["success"]) for line in lines),
        "collided": sum(line["collisions"] > 0 for line in lines),
        "ms": (float(np.median(steps)), float(np.percentile(steps, 95))) if steps.size else None,
    }


def cells(rows: list[Row], out: Path) -> dict[tuple[str, str], list[dict[str, Any]] | None]:
    """(row label, condition) -> the cell's lines (``None``: cut)."""
    return {(row.label, c): cell_lines(row, c, out) for row in rows for c in CONDITIONS}


def complete(row: Row, condition: str, found: dict[tuple[str, str], Any]) -> bool:
    """Whether the cell holds a line for every one of its episodes."""
    lines = found[row.label, condition]
    return lines is not None and len(lines) == len(row.tasks(condition))


def reference(rows: list[Row], condition: str, found: dict[tuple[str, str], Any]) -> Row | None:
    """The row the others are tested against: ``distributed`` on teams, else the best complete MPC row."""
    if CONDITIONS[condition].n_robots > 3:
        peer = [row for row in rows if row.label == PEER and complete(row, condition, found)]
        return peer[0] if peer else None
    mpcs = [row for row in rows if row.kind == "mpc" and complete(row, condition, found)]
    if not mpcs:
        return None
    scores = [summary(found[row.label, condition]) for row in mpcs]
    return mpcs[max(range(len(mpcs)), key=lambda i: (scores[i]["success"], -scores[i]["collided"], -i))]


def verdict(k: int, n: int, k_ref: int, n_ref: int, more: str, fewer: str) -> str:
    """``"lower, differs"``, ``"no difference"``, ...: ``k / n`` against the reference's ``k_ref / n_ref``."""
    if not rates_differ(k, n, k_ref, n_ref):
        return "no difference"
    return f"{more if k / n > k_ref / n_ref else fewer}, differs"


def settings_cost(run: Path) -> tuple[float | None, int | None, str | None]:
    """Wall seconds, robot-steps and the ``--init`` model of one training run, from its ``settings.json``."""
    record = json.loads((run / "settings.json").read_text())
    steps = record.get("timesteps_done", record.get("robot_steps_done"))
    return record.get("wall_time_s"), steps, record.get("settings", {}).get("init")


def training_cost(row: Row) -> tuple[str, str]:
    """The row's training cost as ``(wall, robot-steps)`` texts; a run started from another adds that run's."""
    if row.run is None:
        return "—", "—"
    wall, steps, init = settings_cost(Path(row.run))
    parts = [(wall, steps)]
    if init:
        init_wall, init_steps, _ = settings_cost(Path(init).parent)
        parts.append((init_wall, init_steps))
    walls = " + ".join("—" if w is None else f"{w:.0f}" for w, _ in parts)
    return walls, " + ".join("—" if s is None else f"{s:,}" for _, s in parts)


def _ms(s: dict[str, Any]) -> str:
    return "—" if s["ms"] is None else "{:.2f} / {:.2f}".format(*s["ms"])


def condition_table(rows: list[Row], condition: str, found: dict[tuple[str, str], Any]) -> str:
    """One condition's table, with the reference named in its caption."""
    ref = reference(rows, condition, found)
    ref_s = summary(found[ref.label, condition]) if ref else None
    what = "distributed" if CONDITIONS[condition].n_robots > 3 else "the best MPC row"
    head = [
        f"### {CONDITIONS[condition].text} (`{CONDITIONS[condition].scenario}`)",
        "",
        f"Reference: {what}, here **{ref.label if ref else 'none complete'}**.",
        "",
        "| row | success | vs reference | episodes with a collision | vs reference | ms / step (median / p95) "
        "| training wall (s) | training robot-steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines = found[row.label, condition]
        wall, steps = training_cost(row)
        if lines is None:
            head.append(f"| {row.label} | {row.cut[condition]} | | | | | {wall} | {steps} |")
            continue
        if not lines:
            head.append(f"| {row.label} | not run yet | | | | | {wall} | {steps} |")
            continue
        s = summary(lines)
        partial = "" if complete(row, condition, found) else f" (partial: {s['n']} of {len(row.tasks(condition))})"
        versus = ["—", "—"]
        if ref_s and row is not ref:
            versus = [
                verdict(s["success"], s["n"], ref_s["success"], ref_s["n"], "higher", "lower"),
                verdict(s["collided"], s["n"], ref_s["collided"], ref_s["n"], "more", "fewer"),
            ]
        head.append(
            f"| {row.label} | {format_rate(s['success'], s['n'])}{partial} | {versus[0]} "
            f"| {format_rate(s['collided'], s['n'])} | {versus[1]} | {_ms(s)} | {wall} | {steps} |"
        )
    return "\n".join(head) + "\n"


def _percent(k: int, n: int) -> str:
    lo, hi = (100 * v for v in wilson_interval(k, n))
    return f"{100 * k / n:.0f} [{lo:.0f}, {hi:.0f}]"


def overview(rows: list[Row], found: dict[tuple[str, str], Any]) -> str:
    """Rows by condition: ``success / collisions`` in percent with their Wilson intervals and n; ``—``: cut."""
    conditions = list(CONDITIONS)
    header = [CONDITIONS[c].short for c in conditions]
    out = ["| row | " + " | ".join(header) + " |", "|---|" + "---|" * len(conditions)]
    for row in rows:
        texts = []
        for c in conditions:
            lines = found[row.label, c]
            if lines is None:
                texts.append("—")
            elif not lines:
                texts.append("not run yet")
            else:
                s = summary(lines)
                texts.append(f"{_percent(s['success'], s['n'])} / {_percent(s['collided'], s['n'])}, n = {s['n']}")
        out.append(f"| {row.label} | " + " | ".join(texts) + " |")
    return "\n".join(out) + "\n"


def groups(rows: list[Row]) -> dict[str, list[Row]]:
    """The multi-seed groups, in row order: name -> its runs."""
    out: dict[str, list[Row]] = {}
    for row in rows:
        if row.group:
            out.setdefault(row.group, []).append(row)
    return out


def _iqm(scores: np.ndarray) -> str:
    return "{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(scores))


def iqm_table(rows: list[Row], found: dict[tuple[str, str], Any]) -> str:
    """Across each group's runs, per condition where every run is complete: per-run rates and their IQMs."""
    out = [
        "| group | condition | success per run | IQM of success [95 %] | IQM of collision rate [95 %] |",
        "|---|---|---|---|---|",
    ]
    for name, runs in groups(rows).items():
        for c in CONDITIONS:
            if not all(complete(run, c, found) for run in runs):
                continue
            stats = [summary(found[run.label, c]) for run in runs]
            success = np.array([[s["success"] / s["n"]] for s in stats])
            collided = np.array([[s["collided"] / s["n"]] for s in stats])
            per_run = ", ".join(f"{s['success']}/{s['n']}" for s in stats)
            # Every run without a collision: every resample's IQM is 0, no bootstrap needed.
            collisions = "0 (none in any run)" if not collided.any() else _iqm(collided)
            out.append(
                f"| {name} ({len(runs)} seeds) | {CONDITIONS[c].text} | {per_run} | {_iqm(success)} | {collisions} |"
            )
    return "\n".join(out) + "\n"


def report(rows: list[Row], out: Path) -> str:
    """``COMPARISON.md``: the overview, one table per condition, the IQMs across training seeds."""
    found = cells(rows, out)
    text = [
        "# Learned policies beside the MPCs, cbf and distributed at N = 3, 12 and 24",
        "",
        "Written by `swarm-comparison` (`python -m train.comparison_cli`) from the episode lines alone "
        "(`--report-only`). Rates over episodes with their Wilson 95 % interval and count. *Differs*: "
        "non-overlapping Wilson intervals or a two-proportion test below 0.05 (`rates_differ`) against the "
        "condition's reference. ms / step: wall clock of one team step of the controller (the shield's where "
        "there is one), on the 2-core machine shared with other jobs. Training cost from each run's "
        "`settings.json`: a fine-tuned run adds the run it started from (`own + init`).",
        "",
        "## Overview (success / episodes with a collision, % [Wilson 95 %])",
        "",
        "—: not run (the condition's table says why).",
        "",
        overview(rows, found),
        "## Per condition",
        "",
    ]
    text += [condition_table(rows, c, found) for c in CONDITIONS]
    text += [
        f"## Across training seeds: IQM [stratified bootstrap 95 %, {BOOTSTRAP_REPS} resamples]",
        "",
        "With three runs the IQM is their mean (a quarter of three runs trims none); the interval "
        "resamples the runs, not the episodes.",
        "",
        iqm_table(rows, found),
    ]
    return "\n".join(text)
