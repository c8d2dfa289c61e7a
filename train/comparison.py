"""The RL comparison table (issue 12 item 4) from the sweep lines in this folder.

Each ``*.jsonl`` here is a ``swarm-eval --results`` file (``run_mpc.sh``, ``run_rl.sh``); the
condition is the file name's stem before the first dot (``thesis``, ``thesis_mult``, ``heldout``).
Rates are over episodes with their Wilson 95 % interval and count (``format_rate``); two rates
are called different only where :func:`swarm_env.evaluation.stats.rates_differ` says so.

    python docs/rl/comparison/report.py            # prints the table and writes COMPARISON.md here
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.stats import format_rate, rates_differ, wilson_interval
from swarm_env.evaluation.sweep import read_lines

HERE = Path(__file__).parent
CONDITIONS = {
    "thesis": "thesis, no disturbance",
    "thesis_mult": "thesis, multiplicative bounded 0.4",
    "heldout": "100 held-out random layouts (N = 3, 2 obstacles)",
}
ORDER = (
    "ppo",
    "ppo + shield",
    "maskable-ppo",
    "maskable-ppo + shield",
    "nominal",
    "robust",
    "stochastic",
    "tube",
    "greedy",
    "random + shield",
)
#: (condition, controller) cells that cannot be run, and why.
NOT_APPLICABLE = {("thesis_mult", "tube"): "n/a: no bounded R_M under multiplicative 0.4"}


def label(line: dict[str, Any]) -> str:
    """``ppo``, ``maskable-ppo + shield``, ...: the controller's name without its argument, and its wrapper."""
    name = line["controller"].partition(":")[0]
    return f"{name} + {line['wrapper']}" if line.get("wrapper") else name


def cells() -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Episode lines per (condition, controller label), the last line of each episode key kept."""
    grouped: dict[tuple[str, str], dict[str, dict[str, Any]]] = defaultdict(dict)
    for path in sorted(HERE.glob("*.jsonl")):
        condition = path.name.split(".")[0]
        for line in read_lines(path):
            grouped[condition, label(line)][line["key"]] = line
    return {key: list(lines.values()) for key, lines in grouped.items()}


def summary(lines: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and medians of one cell."""
    n = len(lines)
    robots = len(lines[0]["final_distance"])
    steps = np.concatenate([line["step_solve_ms"] for line in lines])
    parked = [line["parked_step"] for line in lines if line["parked_step"] is not None]
    overridden = [line.get("overridden_robot_steps") for line in lines]
    return {
        "n": n,
        "success": sum(line["success"] for line in lines),
        "collided": sum(line["collisions"] > 0 for line in lines),
        "parked_step": float(np.median(parked)) if parked else None,
        "override_rate": None
        if None in overridden
        else sum(overridden) / sum(line["steps"] * robots for line in lines),
        "ms_median": float(np.median(steps)),
        "ms_p95": float(np.percentile(steps, 95)),
    }


def table(found: dict[tuple[str, str], list[dict[str, Any]]]) -> str:
    """The markdown table: one row per controller, one block of columns per condition."""
    head = "| condition | controller | success | episodes with a collision | shield overrides (robot-steps) "
    head += "| median parked step | ms / step (median, p95) |"
    rows = [head, "|---|---|---|---|---|---|---|"]
    for condition, text in CONDITIONS.items():
        for name in ORDER:
            if (condition, name) in NOT_APPLICABLE:
                rows.append(f"| {text} | {name} | {NOT_APPLICABLE[condition, name]} | | | | |")
                continue
            lines = found.get((condition, name))
            if not lines:
                continue
            s = summary(lines)
            override = "—" if s["override_rate"] is None else f"{100 * s['override_rate']:.2f} %"
            parked = "—" if s["parked_step"] is None else f"{s['parked_step']:.0f}"
            rows.append(
                f"| {text} | {name} | {format_rate(s['success'], s['n'])} | {format_rate(s['collided'], s['n'])} "
                f"| {override} | {parked} | {s['ms_median']:.2f}, {s['ms_p95']:.2f} |"
            )
    return "\n".join(rows)


def _percent(k: int, n: int) -> str:
    """``"96 [90, 98]"``: a rate and its Wilson interval, in percent."""
    lo, hi = (100 * v for v in wilson_interval(k, n))
    return f"{100 * k / n:.0f} [{lo:.0f}, {hi:.0f}]"


def compact_table(found: dict[tuple[str, str], list[dict[str, Any]]]) -> str:
    """The README's table: one row per controller, per condition ``success / collision % [Wilson], n, overrides``."""
    rows = ["| controller | " + " | ".join(CONDITIONS.values()) + " |", "|---|" + "---|" * len(CONDITIONS)]
    for name in ORDER:
        cells_ = []
        for condition in CONDITIONS:
            lines = found.get((condition, name))
            if (condition, name) in NOT_APPLICABLE:
                cells_.append(NOT_APPLICABLE[condition, name])
            elif not lines:
                cells_.append("not run")
            else:
                s = summary(lines)
                text = f"{_percent(s['success'], s['n'])} / {_percent(s['collided'], s['n'])}, n = {s['n']}"
                if s["override_rate"] is not None:
                    text += f", overrides {100 * s['override_rate']:.2f} %"
                cells_.append(text)
        rows.append(f"| {name} | " + " | ".join(cells_) + " |")
    return "\n".join(rows)


def differences(found: dict[tuple[str, str], list[dict[str, Any]]], pairs: list[tuple[str, str]]) -> str:
    """For each condition and pair of controllers: whether success and collision rates differ (``rates_differ``)."""
    out = []
    for condition, text in CONDITIONS.items():
        for a, b in pairs:
            if (condition, a) not in found or (condition, b) not in found:
                continue
            sa, sb = summary(found[condition, a]), summary(found[condition, b])
            verdict = []
            for key in ("success", "collided"):
                differ = rates_differ(sa[key], sa["n"], sb[key], sb["n"])
                word = "differ" if differ else "do not differ"
                verdict.append(f"{key} {sa[key]}/{sa['n']} vs {sb[key]}/{sb['n']}: {word}")
            out.append(f"- {text}: {a} vs {b}: " + "; ".join(verdict))
    return "\n".join(out)


PAIRS = [
    ("ppo", "ppo + shield"),
    ("maskable-ppo", "maskable-ppo + shield"),
    ("ppo", "maskable-ppo"),
    ("ppo + shield", "nominal"),
    ("maskable-ppo", "nominal"),
    ("maskable-ppo", "robust"),
    ("maskable-ppo", "stochastic"),
    ("ppo + shield", "stochastic"),
    ("ppo", "greedy"),
    ("maskable-ppo", "tube"),
]


def main(argv: list[str] | None = None) -> int:
    """Print the table and the pairwise tests; write them to ``COMPARISON.md`` beside this script."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(HERE / "COMPARISON.md"), help="markdown file to write")
    args = parser.parse_args(argv)
    found = cells()
    text = table(found) + "\n\nCompact (success / episodes with a collision, % [Wilson 95 %]):\n\n"
    text += (
        compact_table(found)
        + "\n\nRates compared with `rates_differ` (Wilson overlap or two-proportion test, 5 %):\n\n"
    )
    text += differences(found, PAIRS) + "\n"
    Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
