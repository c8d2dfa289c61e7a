"""Learned policies over training seeds: every run through the shared evaluator, statistics per run and across runs.

Each run is a ``swarm-train`` output folder (``model.zip``, ``settings.json``). Its policy is
evaluated on the conditions of :data:`train.comparison.CONDITIONS` (the same episodes as the
committed comparison: thesis seeds 0..9, thesis under multiplicative bounded 0.4 seeds 0..99,
the 100 held-out layouts), one ``swarm-eval`` line per episode appended to
``RUN/comparison/<condition>.jsonl.gz``; a rerun runs only the episodes a file lacks.

The report (``OUT/RUNS.md``) is computed from the lines alone: per run, success and collision
rates with their Wilson 95 % interval (:func:`swarm_env.evaluation.stats.format_rate`); across
runs, the interquartile mean (IQM, rliable's :func:`rliable.metrics.aggregate_iqm`) of the
per-run success rates with a stratified-bootstrap 95 % interval (:func:`iqm_interval`), per
condition and over all conditions; each run's training cost from its ``settings.json``; and,
for DAgger runs, the validation success after each round (``OUT/rounds.png``); for PPO /
MaskablePPO runs, their training curves from ``RUN/tb`` with the range over runs (``OUT/training.png``).
The bootstrap is written here, as rliable's ``StratifiedBootstrap`` does it (runs resampled
with replacement within each condition, percentile interval), because ``rliable.library``
imports ``arch``, whose 7.2 release does not import under pandas 3::

    python -m train.multirun --out results/dagger --runs seed0 seed1 seed2 --workers 1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from rliable.metrics import aggregate_iqm

from swarm_env.evaluation.stats import format_rate
from train.comparison import CONDITIONS, Sweep, cells, parse_conditions, run_sweeps

#: Resamples of the stratified bootstrap, and its generator's seed (same lines, same interval).
BOOTSTRAP_REPS = 10_000
BOOTSTRAP_SEED = 0


def stratified_resamples(scores: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> np.ndarray:
    """``(reps, runs, tasks)``: the stratified bootstrap's resamples of a ``(runs, tasks)`` score matrix.

    Each task's runs are resampled with replacement on their own (rliable's ``StratifiedBootstrap``).

    Raises:
        ValueError: ``scores`` is not a non-empty 2-D matrix.
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.size == 0:
        raise ValueError(f"scores: expected a (runs, tasks) matrix, got shape {scores.shape}")
    runs, tasks = scores.shape
    picks = np.random.default_rng(seed).integers(runs, size=(reps, runs, tasks))
    return np.take_along_axis(np.broadcast_to(scores, (reps, runs, tasks)), picks, axis=1)


def iqm_interval(scores: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> list[float]:
    """``[IQM, lo, hi]`` of a ``(runs, tasks)`` score matrix: the IQM and its stratified-bootstrap 95 % interval.

    Raises:
        ValueError: ``scores`` is not a non-empty 2-D matrix.
    """
    scores = np.asarray(scores, dtype=np.float64)
    estimates = [aggregate_iqm(sample) for sample in stratified_resamples(scores, reps, seed)]
    lo, hi = np.percentile(estimates, [2.5, 97.5])
    return [float(aggregate_iqm(scores)), float(lo), float(hi)]


def evaluate_runs(runs: list[Path], controller: str, conditions: list[str], workers: int | None, quiet: bool) -> None:
    """Run the episodes each run's ``comparison/`` folder lacks: ``controller:RUN/model.zip`` on ``conditions``."""
    for run in runs:
        sweeps = [Sweep(condition, (f"{controller}:{run / 'model.zip'}",)) for condition in conditions]
        run_sweeps(sweeps, run / "comparison", None, workers, False if quiet else None)


def run_cells(run: Path, conditions: list[str]) -> dict[str, list[dict[str, Any]]]:
    """The episode lines of one run by condition (its single policy's)."""
    found = cells(run / "comparison")
    return {
        condition: [line for (c, _), lines in found.items() if c == condition for line in lines]
        for condition in conditions
    }


def training_cost(run: Path) -> dict[str, Any]:
    """Wall time, robot-steps and (DAgger) expert calls of a run, from its ``settings.json``."""
    record = json.loads((run / "settings.json").read_text())
    return {
        "wall_s": record.get("wall_time_s"),
        "robot_steps": record.get("timesteps_done"),
        "expert_calls": record.get("expert_calls"),
        "seed": record["settings"]["seed"],
    }


def report(runs: list[Path], conditions: list[str], title: str) -> str:
    """``RUNS.md``: per-run Wilson rates and training cost, then the IQM across runs."""
    texts = {key: CONDITIONS[key].text for key in conditions}
    rows = [
        "| run | seed | "
        + " | ".join(f"{texts[c]}: success / collisions" for c in conditions)
        + " | wall (s) | robot-steps | expert calls |"
    ]
    rows.append("|---" * (len(conditions) + 5) + "|")
    success = np.zeros((len(runs), len(conditions)))
    for i, run in enumerate(runs):
        lines, cost = run_cells(run, conditions), training_cost(run)
        cols = []
        for j, condition in enumerate(conditions):
            found = lines[condition]
            n, ok = len(found), sum(line["success"] for line in found)
            collided = sum(line["collisions"] > 0 for line in found)
            success[i, j] = ok / n if n else np.nan
            cols.append(f"{format_rate(ok, n)} / {format_rate(collided, n)}")
        wall, calls = ("—" if cost[key] is None else cost[key] for key in ("wall_s", "expert_calls"))
        rows.append(
            f"| {run.name} | {cost['seed']} | " + " | ".join(cols)
            + f" | {wall} | {cost['robot_steps']} | {calls} |"
        )  # fmt: skip
    iqm = [
        f"| {texts[c]} | " + "{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(success[:, [j]])) + " |"
        for j, c in enumerate(conditions)
    ]
    overall = "{:.3f} [{:.3f}, {:.3f}]".format(*iqm_interval(success))
    return (
        f"# {title}\n\nPer run (Wilson 95 % intervals over episodes):\n\n" + "\n".join(rows)
        + f"\n\nSuccess rate across the {len(runs)} runs: IQM [stratified bootstrap 95 %, {BOOTSTRAP_REPS} resamples]"
        + "\n\n"
        + "| condition | IQM of success |\n|---|---|\n" + "\n".join(iqm) + f"\n| all conditions | {overall} |\n"
    )  # fmt: skip


def plot_rounds(runs: list[Path], path: Path) -> bool:
    """DAgger's validation success after each round against robot-steps: each run, and the mean with its range.

    Returns whether a figure was written (runs without ``rounds`` in ``settings.json`` have no such curve).
    """
    curves = [json.loads((run / "settings.json").read_text()).get("rounds") for run in runs]
    if not all(curves) or any("validation_success_rate" not in c[0] for c in curves):
        return False
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = np.cumsum([[entry["robot_steps"] for entry in curve] for curve in curves], axis=1)
    rates = np.array([[entry["validation_success_rate"] for entry in curve] for curve in curves])
    for run, x, y in zip(runs, steps, rates, strict=True):
        ax.plot(x, y, lw=0.8, alpha=0.6, marker=".", label=run.name)
    ax.fill_between(steps.mean(axis=0), rates.min(axis=0), rates.max(axis=0), alpha=0.2, label="range over runs")
    ax.plot(steps.mean(axis=0), rates.mean(axis=0), color="k", lw=2, label="mean")
    ax.set(xlabel="robot-steps (behaviour cloning, then DAgger rounds)", ylabel="validation success", ylim=(0, 1.02))
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


#: The training-curve tags of :func:`plot_training`: (TensorBoard tag, axis label).
TRAINING_CURVES = (
    ("rollout/ep_rew_mean", "episode return per robot"),
    ("charts/train_parked_fraction", "robots parked at episode end"),
)


def training_curves(
    logged: list[tuple[str, dict[str, tuple[list[int], list[float]]]]], tag: str, points: int = 50
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Runs' scalar ``tag`` on shared robot-steps: the runs that log it, the grid and ``(runs, points)`` values.

    The grid spans from the latest first step to the earliest last step of those runs, so every
    run is interpolated (never extrapolated) and the mean and range over runs are taken at equal
    robot-steps. No run logs ``tag``: no names, an empty grid and a ``(0, 0)`` matrix.
    """
    series = [(name, scalars[tag]) for name, scalars in logged if scalars.get(tag, ([], []))[0]]
    if not series:
        return [], np.zeros(0), np.zeros((0, 0))
    grid = np.linspace(max(s[0][0] for _, s in series), min(s[0][-1] for _, s in series), points)
    curves = np.array([np.interp(grid, steps, values) for _, (steps, values) in series])
    return [name for name, _ in series], grid, curves


def plot_training(runs: list[Path], path: Path) -> bool:
    """PPO / MaskablePPO training curves of the runs with a ``tb/`` folder: each run, the mean and the range.

    Returns whether a figure was written (no run has TensorBoard logs: none).
    """
    from train.monitoring import read_scalars

    logged = [(run.name, read_scalars(run / "tb")) for run in runs if any((run / "tb").rglob("events.out.tfevents.*"))]
    if not logged:
        return False
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(TRAINING_CURVES), figsize=(5 * len(TRAINING_CURVES), 3.5))
    for ax, (tag, label) in zip(axes, TRAINING_CURVES, strict=True):
        names, grid, curves = training_curves(logged, tag)
        if not names:
            continue
        for name, curve in zip(names, curves, strict=True):
            ax.plot(grid, curve, lw=0.8, alpha=0.6, label=name)
        ax.fill_between(grid, curves.min(axis=0), curves.max(axis=0), alpha=0.2, label="range over runs")
        ax.plot(grid, curves.mean(axis=0), color="k", lw=2, label="mean")
        ax.set(xlabel="robot-steps", ylabel=label)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def main(argv: list[str] | None = None) -> int:
    """Evaluate the runs' missing episodes (unless ``--report-only``), then write ``OUT/RUNS.md``."""
    parser = argparse.ArgumentParser(prog="python -m train.multirun", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder holding the runs, and RUNS.md")
    parser.add_argument("--runs", nargs="+", required=True, help="run folders inside --out")
    parser.add_argument("--controller", default="maskable-ppo", help="how the models load (default: %(default)s)")
    parser.add_argument("--conditions", default=",".join(CONDITIONS), help="comma list (default: %(default)s)")
    parser.add_argument("--title", default="Learned policy over training seeds", help="the report's heading")
    parser.add_argument("--workers", type=int, help="processes of each sweep (default: every core)")
    parser.add_argument("--report-only", action="store_true", help="only write the report from the lines there")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    conditions = parse_conditions(parser, args.conditions)
    runs = [args.out / name for name in args.runs]
    missing = [str(run) for run in runs if not (run / "settings.json").is_file()]
    if missing:
        parser.error(f"--runs: no settings.json in {missing}")
    if not args.report_only:
        evaluate_runs(runs, args.controller, conditions, args.workers, args.quiet)
    text = report(runs, conditions, args.title)
    if plot_rounds(runs, args.out / "rounds.png"):
        text += "\n![validation success after each round](rounds.png)\n"
    elif plot_training(runs, args.out / "training.png"):
        text += "\n![training curves over runs](training.png)\n"
    (args.out / "RUNS.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
