"""The table of ``results/sampling/table.md``: sampled motions against the most probable ones, from episode lines alone.

Each sampled row (the ``*.jsonl.gz`` files here, ``--no-deterministic``) is set beside the
deterministic lines of the same policy on the same layouts and, at N = 12 / 24, beside
``distributed``: success and collisions with Wilson 95 % intervals and n, whether success differs
(:func:`swarm_env.evaluation.stats.rates_differ`), the layouts only one of the pair parks with the
exact two-sided McNemar p-value of that split (the pairs share their layouts), the median parked
step with its bootstrap interval, and the robots parked at the end. A reference file that is absent
leaves its rows out. On the held-out N = 3 layouts ``distributed`` parks 100 / 100, as every
switching MPC does (``results/rl/comparison``). Run from the repository root::

    python results/sampling/report.py
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from swarm_env.evaluation.report import summarize  # noqa: E402
from swarm_env.evaluation.stats import format_rate, rates_differ  # noqa: E402
from swarm_env.evaluation.sweep import read_lines  # noqa: E402
from swarm_env.scenario import load_scenario  # noqa: E402
from train.multirun import BOOTSTRAP_REPS, iqm_interval  # noqa: E402

HERE = Path(__file__).resolve().parent
PEER = "distributed"
#: The deterministic lines and the distributed lines that the sampled rows are compared with.
REFERENCES = (
    "results/teams/curriculum_N12.jsonl.gz",
    "results/teams/curriculum_N24.jsonl.gz",
    "results/teams/dagger_N12.jsonl.gz",
    "results/teams/dagger_N24.jsonl.gz",
    "results/teams/distributed_N12.jsonl.gz",
    "results/teams/distributed_N24.jsonl.gz",
    "results/obs_ablation/distributed_N3.jsonl.gz",
    "results/dagger_ft/seed0/comparison/heldout.jsonl.gz",
    "results/dagger_ft/seed1/comparison/heldout.jsonl.gz",
    "results/dagger_ft/seed2/comparison/heldout.jsonl.gz",
    "results/comparison/team12.dagger_ft.jsonl.gz",
    "results/comparison/team24.dagger_ft.jsonl.gz",
)

Cell = tuple[str, str, str]  # (controller, group of layouts, motions)
#: The motions of the deterministic lines.
DET = "most probable"


def read(path: Path) -> list[dict[str, Any]]:
    """The lines of ``path``, none where the file is absent."""
    return read_lines(path) if path.exists() else []


def cells() -> dict[Cell, dict[str, dict[str, Any]]]:
    """Lines by (controller, group, motions), each a map from layout to line.

    Motions: :data:`DET`, ``sampled`` (episode seed 0: the draws that follow the model's load), or
    ``sampled, episode seed S`` (the same controller's generator continued from episode ``S - 1``'s
    draws on the layout, as a sweep over ``--seeds 0..S`` runs them in one worker).

    A group's name is the ``seed=A..B`` range the sweep was asked for; a line run alone (its group a
    single layout) joins the range that holds its layout.
    """
    found = [line for path in sorted(HERE.glob("*.jsonl.gz")) for line in read_lines(path)]
    found += [line for name in REFERENCES for line in read(ROOT / name)]
    ranges = {line["group"] for line in found if ".." in line["group"]}
    out: dict[Cell, dict[str, dict[str, Any]]] = {}
    for line in found:
        group = line["group"]
        if ".." not in group:
            group = next((g for g in sorted(ranges) if in_range(line["scenario"], g)), group)
        if line["settings"].get("deterministic", True) is not False:
            motions = DET
        else:
            motions = "sampled" if line["seed"] == 0 else f"sampled, episode seed {line['seed']}"
        out.setdefault((line["controller"], group, motions), {})[line["scenario"]] = line
    return out


def in_range(scenario: str, group: str) -> bool:
    """Whether layout ``scenario`` (``...,seed=S``) lies in ``group`` (``...,seed=A..B``), same other fields."""
    head, _, seed = scenario.rpartition("seed=")
    ghead, _, span = group.rpartition("seed=")
    lo, _, hi = span.partition("..")
    return head == ghead and seed.isdigit() and int(lo) <= int(seed) <= int(hi)


def label(controller: str) -> str:
    """``maskable-ppo:results/dagger_ft/seed1/model.zip`` -> ``dagger_ft/seed1``."""
    if controller.startswith("maskable-ppo:"):
        run = Path(controller.partition(":")[2]).parent
        return f"{run.parent.name}/{run.name}"
    return controller


def mcnemar(a: dict[str, dict[str, Any]], b: dict[str, dict[str, Any]]) -> str:
    """``"+x / -y, p = z"``: layouts ``a`` parks and ``b`` does not, the reverse, exact two-sided McNemar p."""
    gain = sum(a[s]["success"] and not b[s]["success"] for s in a)
    loss = sum(b[s]["success"] and not a[s]["success"] for s in a)
    p = 1.0 if gain + loss == 0 else stats.binomtest(gain, gain + loss, 0.5).pvalue
    return f"+{gain} / -{loss}, p = {p:.2g}"


def verdict(a: dict[str, dict[str, Any]], b: dict[str, dict[str, Any]] | None) -> str:
    """Whether success differs (rates_differ) and the paired split, on the same layouts only."""
    if not b:
        return "no lines"
    if sorted(a) != sorted(b):
        return "not the same layouts"
    k1, k2 = sum(r["success"] for r in a.values()), sum(r["success"] for r in b.values())
    return f"{'yes' if rates_differ(k1, len(a), k2, len(b)) else 'no'} ({mcnemar(a, b)})"


def row(name: str, group: str, mode: str, lines: dict[str, dict[str, Any]], vs_det: str, vs_peer: str) -> str:
    """One table row."""
    records = [lines[s] for s in sorted(lines)]
    s = summarize(records)
    k, m = s["success_count"], s["episodes"]
    step = s["median_parked_step"]
    interval = s["median_parked_step_ci95"]
    step_text = "—" if step is None else f"{step:.0f}"
    if interval:
        step_text += f" [{interval[0]:.0f}, {interval[1]:.0f}]"
    tolerance = load_scenario(records[0]["scenario"]).goal_tolerance
    parked = np.mean([np.mean(np.asarray(r["final_distance"]) <= tolerance) for r in records])
    caps = ", ".join(sorted({str(r["max_steps"] or "scenario's") for r in records}))
    layouts = group.replace("random:", "")
    return (
        f"| {label(name)} | {layouts} | {caps} | {mode} | {format_rate(k, m)} | "
        f"{format_rate(s['collision_count'], m)} | {vs_det} | {vs_peer} | {step_text} | {100 * parked:.0f} % |"
    )


def order(cell: Cell) -> tuple[int, str, str, str]:
    """Rows by team size, then layouts, then policy, then motions."""
    size = re.search(r"N=(\d+)", cell[1])
    return (int(size.group(1)) if size else 0, cell[1], label(cell[0]), cell[2])


def iqm_table(found: dict[Cell, dict[str, dict[str, Any]]]) -> str:
    """Per run family and layouts with three or more seeds sampled and deterministic: the IQM of each."""
    families: dict[tuple[str, str], list[str]] = {}
    for name, group, motions in found:
        if motions == "sampled" and (name, group, DET) in found:
            families.setdefault((label(name).rpartition("/")[0], group), []).append(name)
    out = [
        f"IQM of the per-run success rates across training seeds [stratified bootstrap 95 %, {BOOTSTRAP_REPS} "
        "resamples]; with three runs the IQM is their mean.",
        "",
        "| runs | layouts | seeds | most probable | sampled |",
        "|---|---|---|---|---|",
    ]
    for (family, group), names in sorted(families.items(), key=lambda kv: order((kv[1][0], kv[0][1], DET))):
        if len(names) < 3:
            continue
        names = sorted(names)
        cols = []
        for motions in (DET, "sampled"):
            scores = np.array([[np.mean([r["success"] for r in found[(n, group, motions)].values()])] for n in names])
            cols.append("{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(scores)))
        seeds = ", ".join(label(n).rpartition("/")[2] for n in names)
        out.append(f"| {family} | {group.replace('random:', '')} | {seeds} | {cols[0]} | {cols[1]} |")
    return "\n".join(out) + "\n" if len(out) > 4 else ""


def table(found: dict[Cell, dict[str, dict[str, Any]]]) -> str:
    """Per sampled cell: its deterministic twin's row, then its own."""
    out = [
        "| policy | layouts | step cap | motions | success [95 % CI] | collisions [95 % CI] | "
        "success differs from deterministic | success differs from distributed | median parked step [95 % CI] | "
        "robots parked |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (name, group, motions), lines in sorted(found.items(), key=lambda kv: order(kv[0])):
        if motions == DET:
            continue
        det = found.get((name, group, DET))
        peer = found.get((PEER, group, DET))
        if det and motions == "sampled":
            out.append(row(name, group, DET, det, "—", verdict(det, peer)))
        out.append(row(name, group, motions, lines, verdict(lines, det), verdict(lines, peer)))
    return "\n".join(out) + "\n"


def disturbed_table() -> str:
    """Thesis under multiplicative bounded 0.4 (``disturbed/``): each run sampled beside its deterministic lines.

    The layout is one; the 100 episode seeds draw the disturbance, so episodes pair by seed.
    """
    out = [
        "Thesis layout under multiplicative bounded 0.4, episode seeds 0..99 (the disturbance drawn per seed; "
        "episodes paired by seed), lines in `disturbed/` beside "
        "`results/dagger_ft/seedS/comparison/thesis_mult.jsonl.gz`.",
        "",
        "| policy | most probable | sampled | collisions, sampled | success differs |",
        "|---|---|---|---|---|",
    ]
    scores = {DET: [], "sampled": []}
    for path in sorted((HERE / "disturbed").glob("*.jsonl.gz")):
        sampled = {line["seed"]: line for line in read_lines(path)}
        run = path.name.removesuffix("_thesis_mult.jsonl.gz").replace("dagger_ft_", "")
        det = {line["seed"]: line for line in read(ROOT / f"results/dagger_ft/{run}/comparison/thesis_mult.jsonl.gz")}
        if sorted(det) != sorted(sampled):
            continue
        k_det, k_s = (sum(r["success"] for r in lines.values()) for lines in (det, sampled))
        n = len(sampled)
        scores[DET].append([k_det / n])
        scores["sampled"].append([k_s / n])
        collisions = sum(r["collisions"] > 0 for r in sampled.values())
        out.append(
            f"| dagger_ft/{run} | {format_rate(k_det, n)} | {format_rate(k_s, n)} | {format_rate(collisions, n)} | "
            f"{verdict(sampled, det)} |"
        )
    if len(scores[DET]) >= 3:
        det_iqm, s_iqm = ("{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(np.array(scores[m]))) for m in scores)
        out.append(f"| IQM over the runs | {det_iqm} | {s_iqm} | | |")
    return "\n".join(out) + "\n" if len(out) > 4 else ""


def main() -> int:
    """Write ``table.md`` here and print it."""
    found = cells()
    text = (
        "# Sampled motions against the most probable ones\n\n"
        "Written by `python results/sampling/report.py` from the episode lines here and the deterministic "
        "lines they are compared with (`REFERENCES` in the script). One episode per layout, no disturbance. "
        "*Differs*: non-overlapping Wilson intervals or a two-proportion test below 0.05; in brackets the "
        "layouts the row parks and the other does not (+), the reverse (-), and the exact McNemar p of that "
        "split. The median parked step is over the episodes that parked.\n\n"
        + table(found)
        + "\n"
        + iqm_table(found)
        + "\n"
        + disturbed_table()
    )
    (HERE / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
