"""Compare reward settings over training seeds against a reference setting, from the stored episode lines.

Each arm is a setting trained with several seeds (run folders with ``comparison/*.jsonl.gz``, as
``train.multirun`` writes them); the first arm is the reference. Per condition and arm this writes
each run's success and collision rates with their Wilson 95 % intervals, the IQM of the runs'
success rates with its stratified-bootstrap 95 % interval (``train.multirun.iqm_interval``), and,
against the reference, whether the two IQM intervals are apart (the verdict the README uses: with
three runs per arm a percentile bootstrap is narrow, so only intervals that do not overlap count),
the difference of the IQMs with a bootstrap 95 % interval (each arm's runs resampled on their own,
as the stratified bootstrap does within a condition), and the seeds whose runs differ from the
reference's run of the same seed (``rates_differ``, two-sided 5 %); and each run's median of the
episodes' smallest clearance, what clearance shaping acts on. Run from the repository root::

    python results/reward_ablation/compare.py OUT.md --title TITLE \\
        --arm NAME=RUN,RUN,RUN --arm NAME=RUN,RUN,RUN ...
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rliable.metrics import aggregate_iqm  # noqa: E402

from swarm_env.evaluation.stats import format_rate, rates_differ  # noqa: E402
from train.comparison import CONDITIONS  # noqa: E402
from train.multirun import BOOTSTRAP_REPS, BOOTSTRAP_SEED, iqm_interval, run_cells  # noqa: E402


def counts(run: Path, condition: str) -> tuple[int, int, int]:
    """``(successes, collided episodes, episodes)`` of one run on one condition."""
    lines = run_cells(run, [condition])[condition]
    return sum(line["success"] for line in lines), sum(line["collisions"] > 0 for line in lines), len(lines)


def median_clearance_cm(run: Path, condition: str) -> float:
    """Median over the run's episodes of the episode's smallest clearance (robot or obstacle), in cm."""
    lines = run_cells(run, [condition])[condition]
    smallest = [min(line["min_robot_clearance"], line["min_obstacle_clearance"]) for line in lines]
    return 100.0 * float(np.median(smallest))


def iqm_difference(arm: np.ndarray, reference: np.ndarray, reps: int = BOOTSTRAP_REPS) -> list[float]:
    """``[difference, lo, hi]``: IQM of ``arm``'s run scores minus the reference's, percentile bootstrap 95 %."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    picks_a = rng.integers(len(arm), size=(reps, len(arm)))
    picks_r = rng.integers(len(reference), size=(reps, len(reference)))
    diffs = [aggregate_iqm(arm[a]) - aggregate_iqm(reference[r]) for a, r in zip(picks_a, picks_r, strict=True)]
    lo, hi = np.percentile(diffs, [2.5, 97.5])
    return [float(aggregate_iqm(arm) - aggregate_iqm(reference)), float(lo), float(hi)]


def seed_of(run: Path) -> int:
    """The training seed in the run's ``settings.json``."""
    return int(json.loads((run / "settings.json").read_text())["settings"]["seed"])


def table(arms: dict[str, list[Path]], condition: str) -> list[str]:
    """The Markdown rows of one condition."""
    ref_name, ref_runs = next(iter(arms.items()))
    ref_counts = {seed_of(run): counts(run, condition) for run in ref_runs}
    rows = [
        f"## {CONDITIONS[condition].text}",
        "",
        "| setting | success per run (seed: rate [Wilson 95 %]) | collided episodes, all runs | IQM of success [95 %] "
        "| IQM intervals apart | IQM minus the reference's [bootstrap 95 %] | runs differing from the reference's run "
        "of the same seed | median smallest clearance per episode (cm), per run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    ref_scores = np.array([ok / n for ok, _, n in ref_counts.values()])
    ref_iqm = iqm_interval(ref_scores[:, None])
    for name, runs in arms.items():
        per_run, scores, collided, episodes, differing = [], [], 0, 0, []
        for run in runs:
            seed, (ok, hit, n) = seed_of(run), counts(run, condition)
            per_run.append(f"{seed}: {format_rate(ok, n)}")
            scores.append(ok / n)
            collided, episodes = collided + hit, episodes + n
            if name != ref_name and seed in ref_counts:
                ref_ok, _, ref_n = ref_counts[seed]
                if rates_differ(ok, n, ref_ok, ref_n):
                    differing.append(f"{seed} ({'higher' if ok / n > ref_ok / ref_n else 'lower'})")
        interval = iqm_interval(np.array(scores)[:, None])
        iqm = "{:.3f} [{:.3f}, {:.3f}]".format(*interval)
        if name == ref_name:
            apart, diff, seeds = "—", "—", "—"
        else:
            apart = "yes" if interval[1] > ref_iqm[2] or interval[2] < ref_iqm[1] else "no"
            diff = "{:+.3f} [{:+.3f}, {:+.3f}]".format(*iqm_difference(np.array(scores), ref_scores))
            seeds = ", ".join(differing) or "none"
        rows.append(
            f"| {name} | "
            + "; ".join(per_run)
            + f" | {format_rate(collided, episodes)} | {iqm} | {apart} | {diff} | {seeds} | "
            + ", ".join(f"{median_clearance_cm(run, condition):.1f}" for run in runs)
            + " |"
        )
    return rows + [""]


def main(argv: list[str] | None = None) -> int:
    """Parse the arms and write the comparison to ``OUT``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the Markdown file to write")
    parser.add_argument("--title", required=True)
    parser.add_argument("--arm", action="append", required=True, help="NAME=RUN,RUN,...; the first is the reference")
    parser.add_argument("--conditions", default=",".join(CONDITIONS))
    args = parser.parse_args(argv)
    arms = {}
    for arm in args.arm:
        name, _, runs = arm.partition("=")
        if not runs:
            parser.error(f"--arm: expected NAME=RUN,RUN,..., got {arm!r}")
        arms[name] = [Path(run) for run in runs.split(",")]
    lines = [f"# {args.title}", "", f"Reference: {next(iter(arms))}. " + "; ".join(
        f"{name}: " + ", ".join(str(run) for run in runs) for name, runs in arms.items()
    ) + ".", ""]  # fmt: skip
    for condition in args.conditions.split(","):
        lines += table(arms, condition)
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
