"""From episode records to the swarm-eval/1 JSON and the markdown tables (SPEC sections 6 and 9).

Every number of a summary is computed from the per-episode records alone (the lines of a
``--results`` file), so a report can be rebuilt from its lines: rates with Wilson 95 %
intervals, medians with bootstrap intervals, and the solve-time percentiles over all steps of
all episodes (each record carries its steps' solve times as ``step_solve_ms``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from swarm_env.evaluation.stats import bootstrap_median_interval, wilson_interval

SCHEMA = "swarm-eval/1"
SCHEMA_ALL = "swarm-eval-all/1"
#: Raw per-step data kept in the episode lines but not in the JSON's ``episodes``.
RAW_KEYS = ("step_solve_ms",)


def round_or_none(x: float | None, digits: int = 4) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), digits)


def _median(values: list[float]) -> tuple[float | None, list[float] | None]:
    if not values:
        return None, None
    return float(np.median(values)), bootstrap_median_interval(values)


def _rate(flags: list[bool], name: str) -> dict[str, Any]:
    n = len(flags)
    k = int(sum(flags))
    return {f"{name}_rate": k / n, f"{name}_ci95": wilson_interval(k, n), f"{name}_count": k}


def _present(values: Iterable[Any]) -> list[float]:
    return [v for v in values if v is not None]


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``summary`` block: rates with Wilson intervals, medians with bootstrap intervals, solve times.

    ``solve_time_ms_median`` and ``solve_time_ms_p95`` are taken over every step of every
    episode (records without ``step_solve_ms`` contribute their own median and p95 only).

    Raises:
        ValueError: no records.
    """
    if not records:
        raise ValueError("summary: no episodes to summarise")
    summary: dict[str, Any] = {"episodes": len(records)}
    summary.update(_rate([r["success"] for r in records], "success"))
    summary.update(_rate([r["collisions"] > 0 for r in records], "collision"))
    summary.update(_rate([r["parked_step"] is not None for r in records], "parked"))
    for key, values in (
        ("median_parked_step", _present(r["parked_step"] for r in records)),
        ("median_min_robot_clearance", _present(r["min_robot_clearance"] for r in records)),
        ("median_min_obstacle_clearance", _present(r["min_obstacle_clearance"] for r in records)),
    ):
        median, interval = _median(values)
        summary[key] = median
        summary[f"{key}_ci95"] = interval
    summary.update(_solve_times(records))
    summary["fallbacks"] = sum(r["fallbacks"] for r in records)
    summary["time_limit_steps"] = sum(r.get("statuses", {}).get("time_limit", 0) for r in records)
    summary["node_limit_steps"] = sum(r.get("statuses", {}).get("node_limit", 0) for r in records)
    summary["min_robot_clearance"] = min(_present(r["min_robot_clearance"] for r in records), default=None)
    summary["min_obstacle_clearance"] = min(_present(r["min_obstacle_clearance"] for r in records), default=None)
    summary["constraint_violation_rate"] = round_or_none(
        float(np.mean([r["constraint_violation_rate"] for r in records])), 5
    )
    return summary


def solver_limit_steps(summary: dict[str, Any]) -> int:
    """Steps whose plan was the best found within a budget: the node limit or the wall-clock guard."""
    return int(summary.get("time_limit_steps", 0)) + int(summary.get("node_limit_steps", 0))


def _solve_times(records: list[dict[str, Any]]) -> dict[str, float | None]:
    steps = [t for r in records for t in r.get("step_solve_ms", ())]
    if not steps:  # records from a JSON report: only their own percentiles survive
        steps = _present(r["solve_time_ms"]["median"] for r in records)
    if not steps:
        return {"solve_time_ms_median": None, "solve_time_ms_p95": None, "solve_time_ms_max": None}
    t = np.asarray(steps)
    return {
        "solve_time_ms_median": round_or_none(float(np.median(t)), 3),
        "solve_time_ms_p95": round_or_none(float(np.percentile(t, 95)), 3),
        "solve_time_ms_max": round_or_none(float(t.max()), 3),
    }


def build_result(
    controller: str, scenario: str, disturbance: dict[str, Any], settings: dict[str, Any], records: list[dict[str, Any]]
) -> dict[str, Any]:
    """One swarm-eval/1 result: the episodes (without their raw per-step data) and their summary."""
    return {
        "schema": SCHEMA,
        "controller": controller,
        "scenario": scenario,
        "disturbance": disturbance,
        "settings": settings,
        "episodes": [{k: v for k, v in r.items() if k not in RAW_KEYS} for r in records],
        "summary": summarize(records),
    }


def _pct(rate: float | None, interval: list[float] | None, count: int, n: int) -> str:
    if rate is None or interval is None:
        return "—"
    return f"{count}/{n} [{100 * interval[0]:.0f}, {100 * interval[1]:.0f}] %"


def format_table(results: list[dict[str, Any]]) -> str:
    """Side-by-side markdown table of several results: rates as ``k/n [lo, hi] %`` (Wilson 95 %)."""
    header = (
        "| controller | scenario | success | collisions | median parked step [95 % CI] | min robot clr (m) "
        "| min obstacle clr (m) | fallbacks | solver-limit steps | solve median (ms) | solve p95 (ms) |"
    )
    lines = [header, "|" + "---|" * 11]
    for r in results:
        s = r["summary"]
        n = s["episodes"]
        parked = fmt(s["median_parked_step"])
        if s.get("median_parked_step_ci95"):
            lo, hi = s["median_parked_step_ci95"]
            parked += f" [{fmt(lo)}, {fmt(hi)}]"
        lines.append(
            f"| {r['controller']} | {r['scenario']} "
            f"| {_pct(s['success_rate'], s['success_ci95'], s['success_count'], n)} "
            f"| {_pct(s['collision_rate'], s['collision_ci95'], s['collision_count'], n)} | {parked} "
            f"| {fmt(s['min_robot_clearance'])} | {fmt(s['min_obstacle_clearance'])} | {s['fallbacks']} "
            f"| {solver_limit_steps(s)} | {fmt(s['solve_time_ms_median'])} | {fmt(s['solve_time_ms_p95'])} |"
        )
    return "\n".join(lines)


def fmt(value: Any) -> str:
    """A table cell: ``—`` for nothing, three significant digits below 1000."""
    if value is None:
        return "—"
    if isinstance(value, float):
        if value.is_integer() and abs(value) >= 1:
            return str(int(value))
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)
