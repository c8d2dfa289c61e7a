"""The longer fine-tuning against results/dagger_ft and the best MPCs, from the episode lines alone (writes compare.md).

Per training seed and condition: success and collisions with Wilson 95 % intervals, the paired split against the
same seed's 600k-step run (the two runs share every episode: layouts, episode seeds), ``rates_differ`` against that
run and against the condition's reference controller, and whether the issue's target holds. Across the three
seeds: the IQM of the per-run success rates with its stratified-bootstrap interval (``train.multirun``).

    python results/dagger_ft_long/compare.py
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.stats import format_rate, rates_differ
from train.multirun import BOOTSTRAP_REPS, iqm_interval

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
SEEDS = (0, 1, 2)
G12 = "random:N=12,obstacles=2,seed=2000000000..2000000019"
G24 = "random:N=24,obstacles=4,seed=2000000000..2000000019"

#: condition -> (label, lines of a long run, lines of the 600k run, reference (file, controller), target text).
CONDITIONS: dict[str, dict[str, Any]] = {
    "thesis": {
        "label": "thesis, no disturbance (10 seeds)",
        "long": "seed{s}/comparison/thesis.jsonl.gz",
        "short": "results/dagger_ft/seed{s}/comparison/thesis.jsonl.gz",
        "reference": ("results/rl/comparison/thesis.jsonl.gz", "nominal"),
        "target": None,
    },
    "thesis_mult": {
        "label": "thesis, multiplicative bounded 0.4 (100 seeds)",
        "long": "seed{s}/comparison/thesis_mult.jsonl.gz",
        "short": "results/dagger_ft/seed{s}/comparison/thesis_mult.jsonl.gz",
        "reference": ("results/rl/comparison/thesis_mult.jsonl.gz", "stochastic"),
        "target": "absolute",  # >= 95 / 100, no collision
    },
    "heldout": {
        "label": "100 held-out layouts (N = 3, 2 obstacles)",
        "long": "seed{s}/comparison/heldout.jsonl.gz",
        "short": "results/dagger_ft/seed{s}/comparison/heldout.jsonl.gz",
        "reference": ("results/rl/comparison/heldout.jsonl.gz", "nominal"),
        "target": "reference",  # not different from the best MPC, no collision
    },
    "N12": {
        "label": f"N = 12, 20 layouts (`{G12}`, 1500 steps)",
        "long": "teams/seed{s}_N12.jsonl.gz",
        "short": "results/comparison/team12.dagger_ft.jsonl.gz",
        "reference": ("results/teams/distributed_N12.jsonl.gz", "distributed"),
        "target": "reference",
    },
    "N24": {
        "label": f"N = 24, 20 layouts (`{G24}`, 1500 steps)",
        "long": "teams/seed{s}_N24.jsonl.gz",
        "short": "results/comparison/team24.dagger_ft.jsonl.gz",
        "reference": ("results/teams/distributed_N24.jsonl.gz", "distributed"),
        "target": "reference",
    },
}


def read(path: Path, controller: str | None = None) -> dict[tuple[str, int], dict[str, Any]]:
    """Episode lines by (scenario, seed), of one controller when given; empty when the file is absent."""
    if not path.exists():
        return {}
    with gzip.open(path, "rt") as lines:
        found = [json.loads(line) for line in lines]
    return {(e["scenario"], e["seed"]): e for e in found if controller is None or e["controller"] == controller}


def mcnemar(a: dict, b: dict) -> str:
    """Episodes ``a`` parks and ``b`` does not (+), the reverse (-), and the exact two-sided McNemar p."""
    shared = a.keys() & b.keys()
    plus = sum(a[k]["success"] and not b[k]["success"] for k in shared)
    minus = sum(b[k]["success"] and not a[k]["success"] for k in shared)
    n = plus + minus
    p = 1.0 if n == 0 else min(1.0, 2 * sum(math.comb(n, i) for i in range(min(plus, minus) + 1)) / 2**n)
    return f"+{plus} / -{minus}, p = {p:.2g}"


def counts(lines: dict) -> tuple[int, int, int]:
    """(successes, episodes with a collision, episodes)."""
    values = list(lines.values())
    return sum(e["success"] for e in values), sum(e["collisions"] > 0 for e in values), len(values)


def target_met(kind: str | None, ok: int, collided: int, n: int, ref: tuple[int, int, int]) -> str:
    """The issue's target on this condition: yes / no (why), or — where it sets none."""
    if kind is None or n == 0:
        return "—"
    if collided:
        return "no (collisions)"
    if kind == "absolute":
        return "yes" if ok >= 95 * n / 100 else "no (< 95 / 100)"
    return "no (differs)" if rates_differ(ok, n, ref[0], ref[2]) else "yes"


#: Sampled draws on the held-out layouts: file suffix -> ``--sample-seed``.
DRAWS = {"": 0, "_draw1": 1}


def sampled_rows() -> list[str]:
    """The held-out layouts with sampled motions (each ``--sample-seed``) beside each run's most probable motion."""
    ref = counts(read(ROOT / CONDITIONS["heldout"]["reference"][0], "nominal"))
    rows = [
        "",
        "## 100 held-out layouts, motions sampled (`--no-deterministic --sample-seed K`, one draw per layout and K)",
        "",
        "Paired split: the layouts the sampled row parks and the most probable motion does not (+), the reverse (-).",
        "",
        "| seed | sample seed | most probable | sampled | sampled collisions | paired split | differs from nominal "
        "| target met |",
        "|---|---|---|---|---|---|---|---|",
    ]
    iqms = []
    for suffix, sample_seed in DRAWS.items():
        scores = []
        for s in SEEDS:
            drawn = read(HERE / f"sampled/seed{s}_heldout{suffix}.jsonl.gz")
            if not drawn:
                continue
            mode = read(HERE / CONDITIONS["heldout"]["long"].format(s=s))
            (ok, collided, n), (ok0, _, n0) = counts(drawn), counts(mode)
            scores.append(ok / n)
            differs = "yes" if rates_differ(ok, n, ref[0], ref[2]) else "no"
            rows.append(
                f"| {s} | {sample_seed} | {format_rate(ok0, n0)} | {format_rate(ok, n)} | {format_rate(collided, n)} "
                f"| {mcnemar(drawn, mode)} | {differs} | {target_met('reference', ok, collided, n, ref)} |"
            )
        if len(scores) == len(SEEDS):
            iqm = "{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(np.array(scores)[:, None]))
            iqms.append(f"sample seed {sample_seed}: {iqm}")
    if iqms:
        rows += ["", f"IQM of the sampled rows across the three seeds: {'; '.join(iqms)}."]
    return rows


def main() -> None:
    out = ["# The longer fine-tuning against `results/dagger_ft` and the best MPCs", ""]
    out.append(
        "Written by `python results/dagger_ft_long/compare.py` from the episode lines. *1.8M*: this folder's runs; "
        "*0.6M*: `results/dagger_ft` (the same seeds, the same episodes). Paired split: the episodes the 1.8M run "
        "succeeds in and the 0.6M run does not (+), the reverse (-), exact McNemar p. *Differs*: `rates_differ` "
        "(non-overlapping Wilson intervals or a two-proportion test below 0.05)."
    )
    iqm_rows = []
    for spec in CONDITIONS.values():
        ref_file, ref_controller = spec["reference"]
        ref = counts(read(ROOT / ref_file, ref_controller))
        out += ["", f"## {spec['label']}", "", f"Reference: `{ref_controller}`, {format_rate(ref[0], ref[2])}.", ""]
        out.append(
            "| seed | 0.6M success | 1.8M success | 1.8M collisions | 1.8M vs 0.6M: paired split | differs from 0.6M "
            f"| differs from {ref_controller} | target met |"
        )
        out.append("|---|---|---|---|---|---|---|---|")
        scores = {"0.6M": [], "1.8M": []}
        for s in SEEDS:
            long = read(HERE / spec["long"].format(s=s))
            short = read(ROOT / spec["short"].format(s=s), f"maskable-ppo:results/dagger_ft/seed{s}/model.zip")
            if not long:
                continue
            (ok, collided, n), (ok0, _, n0) = counts(long), counts(short)
            scores["1.8M"].append(ok / n)
            if n0:
                scores["0.6M"].append(ok0 / n0)
            out.append(
                f"| {s} | {format_rate(ok0, n0)} | {format_rate(ok, n)} | {format_rate(collided, n)} "
                f"| {mcnemar(long, short) if n0 else '—'} | {'yes' if n0 and rates_differ(ok, n, ok0, n0) else 'no'} "
                f"| {'yes' if rates_differ(ok, n, ref[0], ref[2]) else 'no'} "
                f"| {target_met(spec['target'], ok, collided, n, ref)} |"
            )
        for name, values in scores.items():
            if len(values) == len(SEEDS):
                iqm = "{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(np.array(values)[:, None]))
                iqm_rows.append(f"| {spec['label']} | {name} | {iqm} |")
    out += [
        "",
        f"## Across the three seeds: IQM of success [stratified bootstrap 95 %, {BOOTSTRAP_REPS} resamples]",
        "",
        "With three runs the IQM is their mean.",
        "",
        "| condition | fine-tuning | IQM |",
        "|---|---|---|",
        *iqm_rows,
        *sampled_rows(),
    ]
    (HERE / "compare.md").write_text("\n".join(out) + "\n")


if __name__ == "__main__":
    main()
