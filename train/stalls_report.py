"""Tables of the stall records (:mod:`train.stalls`) and of the stall-DAgger runs' evaluations.

``python -m train.stalls_report --dir results/stalls`` reads ``DIR/<set>.<policy>.jsonl`` (one
stall record per failed episode) and the evaluation lines ``DIR/eval/*.jsonl.gz`` beside the
committed lines they are compared with, and writes ``DIR/STALLS.md``. Every rate goes out with
its Wilson 95 % interval and count (:func:`swarm_env.evaluation.stats.format_rate`).
"""

from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.stats import format_rate
from swarm_env.evaluation.sweep import read_lines
from train.comparison_tables import summary, verdict
from train.stalls import BLOCKERS, read_records

#: The layout sets, in the tables' order: file prefix -> title.
SETS = {
    "team24": "N = 24, `random:N=24,obstacles=4,seed=2000000000..2000000019`",
    "team12": "N = 12, `random:N=12,obstacles=2,seed=2000000000..2000000019`",
    "heldout": "N = 3, held-out failures of `random:N=3,obstacles=2,seed=1000000000..1000000099`",
}
#: Team size and episodes of each set (one episode per layout).
SIZES = {"team24": (24, 20), "team12": (12, 20), "heldout": (3, 100)}


def robot_table(records: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Per policy: reproduction, unparked robots, frozen share, path blockers and the arc's mask."""
    head = "| policy | failed episodes reproduced | unparked robots (per episode) | frozen | frozen: blocker " + (
        " / ".join(BLOCKERS) + " | moving: blocker " + " / ".join(BLOCKERS) + " | frozen with the arc masked |"
    )
    rows = [head, "|" + "---|" * 7]
    for policy, recs in records.items():
        robots = [r for rec in recs for r in rec["unparked"]]
        per = [len(rec["unparked"]) for rec in recs]
        frozen = [r for r in robots if r["state"] == "frozen"]
        moving = [r for r in robots if r["state"] == "moving"]
        by = [Counter(r["blocker"] for r in group) for group in (frozen, moving)]
        rows.append(
            f"| {policy} | {sum(r['reproduced'] for r in recs)} / {len(recs)} | {len(robots)} "
            f"({min(per, default=0)}-{max(per, default=0)}) | {format_rate(len(frozen), len(robots))} | "
            + " / ".join(str(by[0][b]) for b in BLOCKERS)
            + " | "
            + " / ".join(str(by[1][b]) for b in BLOCKERS)
            + f" | {format_rate(sum(r['arc_masked'] for r in frozen), len(frozen))} |"
        )
    return rows


def stall_rate_table(records: dict[str, list[dict[str, Any]]], n_robots: int, episodes: int) -> list[str]:
    """Per policy: the share of robot-episodes left unparked, and the success it predicts if robots stalled alone.

    If each robot stalled independently with probability ``p``, a team would park with probability
    ``(1 - p) ** N``: set beside the observed success, it says whether the failures at large ``N`` are
    the same per-robot stall, met more often.
    """
    rows = [
        "| policy | robots left unparked / robot-episodes | predicted success (1 - p)^N | observed success |",
        "|---|---|---|---|",
    ]
    for policy, recs in records.items():
        stalled = sum(len(rec["unparked"]) for rec in recs)
        p = stalled / (n_robots * episodes)
        rows.append(
            f"| {policy} | {format_rate(stalled, n_robots * episodes)} | {100 * (1 - p) ** n_robots:.0f} % | "
            f"{format_rate(episodes - len(recs), episodes)} |"
        )
    return rows


def label_table(records: dict[str, list[dict[str, Any]]], expert: str) -> list[str]:
    """Per policy, over the frozen robots' last-window states: the arc allowed, the expert's arc, the policy's."""
    rows = [
        f"| policy | frozen robots | window states | arc allowed | {expert} arcs | of them where the masks forbid "
        f"it | frozen robots {expert} arcs (allowed) at least once | policy's argmax arc | policy's mean P(arc) "
        f"where {expert} arcs (allowed) | its largest P(arc) where allowed (median over robots) |",
        "|" + "---|" * 10,
    ]
    for policy, recs in records.items():
        entries = []
        for rec in recs:
            frozen = {r["robot"] for r in rec["unparked"] if r["state"] == "frozen"}
            entries += [e for e in rec["labels"].get(expert, []) if e["robot"] in frozen]
        if not entries:
            continue
        states = sum(e["states"] for e in entries)
        allowed = sum(e["arc_allowed"] for e in entries)
        taught = sum(e["expert_arc_allowed"] for e in entries)
        arcs = sum(e["expert_arc"] for e in entries)
        taught_entries = [e for e in entries if e["expert_arc_allowed"]]
        weighted = sum(e["policy_p_arc_at_expert_arc"] * e["expert_arc_allowed"] for e in taught_entries)
        peaks = [e["policy_p_arc_max"] for e in entries if e["policy_p_arc_max"] is not None]
        rows.append(
            f"| {policy} | {len(entries)} | {states} | {format_rate(allowed, states)} | "
            f"{format_rate(arcs, states)} | {format_rate(arcs - taught, arcs)} | "
            f"{format_rate(sum(e['expert_arc_allowed'] > 0 for e in entries), len(entries))} | "
            f"{sum(e['policy_arc'] for e in entries)} | "
            f"{f'{weighted / taught:.4f}' if taught else '—'} | "
            f"{f'{float(np.median(peaks)):.4f}' if peaks else '—'} |"
        )
    return rows


def recovery_table(records: dict[str, list[dict[str, Any]]], expert: str) -> list[str]:
    """Per policy: the expert started from the stalled team parks every robot? And the stalled ones?"""
    rows = [
        f"| policy | {expert} parks the whole team from the stall | stalled robots it parks | its steps (median) |",
        "|---|---|---|---|",
    ]
    for policy, recs in records.items():
        runs = [(rec["recovery"][expert], len(rec["unparked"])) for rec in recs if expert in rec["recovery"]]
        if not runs:
            continue
        steps = [run["steps"] for run, _ in runs if run["success"]]
        rows.append(
            f"| {policy} | {format_rate(sum(run['success'] for run, _ in runs), len(runs))} | "
            f"{format_rate(sum(run['stalled_parked'] for run, _ in runs), sum(n for _, n in runs))} | "
            f"{int(np.median(steps)) if steps else '—'} |"
        )
    return rows


def masked_table(lines: dict[str, list[dict[str, Any]]], expert: str) -> list[str]:
    """Per source: the expert under the masks (:mod:`train.stalls_masked`) parks? Its yielding and replaced motions."""
    rows = [
        f"| start | {expert} under the masks parks the whole team | stalled robots it parks | parked robots it moves "
        "off their goal (episodes) | motions the masks replaced (median per episode) |",
        "|---|---|---|---|---|",
    ]
    for source, runs in lines.items():
        stalled = [r for r in runs if r["start"] == "stall"]
        total = sum(r["stalled"] for r in stalled)
        parked = format_rate(sum(r["stalled_parked"] for r in stalled), total) if stalled else "—"
        rows.append(
            f"| {source} | {format_rate(sum(r['success'] for r in runs), len(runs))} | {parked} | "
            f"{format_rate(sum(r['yielded'] > 0 for r in runs), len(runs))} | "
            f"{int(np.median([r['replaced'] for r in runs]))} |"
        )
    return rows


def comparison_table(rows: Sequence[tuple[str, list[dict[str, Any]]]], references: Sequence[str]) -> list[str]:
    """Success and collisions of each row, and whether its success differs from each reference row's."""
    cells = {name: summary(lines) for name, lines in rows}
    out = [
        "| policy | success | episodes with a collision | " + " | ".join(f"vs {r}" for r in references) + " |",
        "|" + "---|" * (3 + len(references)),
    ]
    for name, cell in cells.items():
        k, n = cell["success"], cell["n"]
        verdicts = [
            "—" if ref == name else verdict(k, n, cells[ref]["success"], cells[ref]["n"], "higher", "lower")
            for ref in references
        ]
        collided = format_rate(cell["collided"], n)
        out.append(f"| {name} | {format_rate(k, n)} | {collided} | " + " | ".join(verdicts) + " |")
    return out


def report(directory: Path, groups: dict[str, list[tuple[str, Path, str]]]) -> str:
    """The markdown of ``STALLS.md``: the stall tables per set, then the evaluations in ``groups``.

    Args:
        directory: where the stall records lie.
        groups: evaluated set title -> rows ``(name, lines file, controller name)``.
    """
    parts = ["# Stalls of the learned policies, and DAgger from stalled states", ""]
    for prefix, title in SETS.items():
        # The committed policies' stalls, then those of the stall-DAgger runs (``DIR/after``).
        files = sorted(directory.glob(f"{prefix}.*.jsonl")) + sorted(directory.glob(f"after/{prefix}.*.jsonl"))
        if not files:
            continue
        records = {f.name.split(".")[1]: read_records(f) for f in files}
        parts += [f"## {title}", "", *robot_table(records), "", *stall_rate_table(records, *SIZES[prefix]), ""]
        experts = sorted({e for recs in records.values() for rec in recs for e in rec["recovery"]})
        for expert in experts:
            parts += [*label_table(records, expert), "", *recovery_table(records, expert), ""]
        masked = {f.name.split(".")[1]: read_records(f) for f in sorted(directory.glob(f"masked/{prefix}.*.jsonl"))}
        if masked:
            parts += [*masked_table(masked, "distributed"), ""]
    for title, rows in groups.items():
        loaded = []
        for name, path, controller in rows:
            lines = [ln for ln in read_lines(path) if ln["controller"] == controller]
            if lines:
                loaded.append((name, lines))
        references = [name for name, _ in loaded if name in ("distributed", "init")]
        parts += [f"## Evaluation: {title}", "", *comparison_table(loaded, references), ""]
    return "\n".join(parts)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m train.stalls_report``: writes ``DIR/STALLS.md``."""
    parser = argparse.ArgumentParser(prog="python -m train.stalls_report", description=__doc__.split("\n")[0])
    parser.add_argument("--dir", default="results/stalls")
    parser.add_argument("--runs", nargs="*", default=[], help="stall-DAgger run folders under DIR/train")
    parser.add_argument("--init", default="results/dagger_ft/seed2/model.zip", help="the runs' warm start")
    args = parser.parse_args(argv)
    directory = Path(args.dir)
    init = f"maskable-ppo:{args.init}"
    groups: dict[str, list[tuple[str, Path, str]]] = {}
    for n, size in ((24, "team24"), (12, "team12")):
        rows = [
            ("distributed", Path(f"results/teams/distributed_N{n}.jsonl.gz"), "distributed"),
            ("init", Path(f"results/comparison/{size}.dagger_ft.jsonl.gz"), init),
        ]
        rows += [(run, directory / f"eval/{size}.{run}.jsonl.gz", f"maskable-ppo:{directory}/train/{run}/model.zip")
                 for run in args.runs]  # fmt: skip
        groups[SETS[size].split(",")[0] + ", 20 layouts"] = rows
    held = [
        ("distributed", Path("results/comparison/heldout.mpc.jsonl.gz"), "distributed"),
        ("init", Path(args.init).parent / "comparison/heldout.jsonl.gz", init),
    ]
    held += [(run, directory / f"eval/heldout.{run}.jsonl.gz", f"maskable-ppo:{directory}/train/{run}/model.zip")
             for run in args.runs]  # fmt: skip
    groups["N = 3, 100 held-out layouts"] = held
    (directory / "STALLS.md").write_text(report(directory, groups) + "\n")


if __name__ == "__main__":
    main()
