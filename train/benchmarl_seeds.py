"""BenchMARL runs over training seeds: their lines where :mod:`train.multirun` reads them, its report, learning curves.

Each run is a ``swarm-benchmarl --evaluate`` output folder (``policy.pt``, ``settings.json``,
``learning_curve.csv`` and the lines of :func:`train.comparison.mappo_sweeps`). For each
deterministic sweep this links ``RUN/comparison/<condition>.jsonl.gz`` to the run's own lines
file (a relative symbolic link: the same episodes, stored once), so that ``python -m
train.multirun --report-only`` computes the per-run Wilson rates and the IQM across runs from
them as it does for ``swarm-train`` runs; the sampled sweep (motions drawn) is left out, being
another policy. Then it writes ``OUT/RUNS.md`` through :func:`train.multirun.main` and
``OUT/learning_curves.png``: each run's return per robot and reward per robot-step against
frames, their mean and the range over runs::

    python -m train.benchmarl_seeds --out results/mappo_masked --runs seed0 seed1 seed2
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from pathlib import Path

import numpy as np

from train import multirun
from train.comparison import mappo_sweeps

#: The learning-curve columns plotted: (column of learning_curve.csv, axis label).
CURVES = (("mean_return", "return per robot (ended episodes)"), ("mean_reward", "mean reward per robot-step"))


def link_lines(run: Path) -> list[Path]:
    """``RUN/comparison/<condition>.jsonl.gz`` -> ``../<lines>.jsonl.gz`` for each deterministic sweep; the links.

    Raises:
        ValueError: a run without one of those lines files (evaluate it first).
    """
    folder = run / "comparison"
    folder.mkdir(exist_ok=True)
    links = []
    for sweep, lines_name, _ in mappo_sweeps(run / "policy.pt"):
        if sweep.settings:  # the sampled policy: another controller setting than the comparison's
            continue
        target = run / f"{lines_name}.jsonl.gz"
        if not target.is_file():
            raise ValueError(f"runs: {str(run)!r} has no {target.name} (swarm-benchmarl --evaluate-only --out {run})")
        link = folder / f"{sweep.condition}.jsonl.gz"
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(os.path.relpath(target, folder))
        links.append(link)
    return links


def read_curve(run: Path) -> dict[str, tuple[list[float], list[float]]]:
    """Each :data:`CURVES` column of ``RUN/learning_curve.csv`` against frames, batches without a value dropped."""
    with (run / "learning_curve.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    curves = {}
    for key, _ in CURVES:
        kept = [(float(row["frames"]), float(row[key])) for row in rows if not math.isnan(float(row[key]))]
        curves[key] = ([frames for frames, _ in kept], [value for _, value in kept])
    return curves


def plot_curves(runs: list[Path], path: Path, title: str) -> None:
    """Each run's curves, their mean and range over runs on a shared frame grid (:func:`multirun.training_curves`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    logged = [(run.name, read_curve(run)) for run in runs]
    fig, axes = plt.subplots(1, len(CURVES), figsize=(5 * len(CURVES), 3.5))
    for ax, (key, label) in zip(axes, CURVES, strict=True):
        names, grid, curves = multirun.training_curves(logged, key)
        for name, curve in zip(names, curves, strict=True):
            ax.plot(grid, curve, lw=0.8, alpha=0.6, label=name)
        if names:
            ax.fill_between(grid, curves.min(axis=0), curves.max(axis=0), alpha=0.2, label="range over runs")
            ax.plot(grid, np.mean(curves, axis=0), color="k", lw=2, label="mean")
        ax.set(xlabel="frames (team steps)", ylabel=label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Link every run's lines, write ``OUT/RUNS.md`` (train.multirun, from the lines alone) and the curves."""
    parser = argparse.ArgumentParser(prog="python -m train.benchmarl_seeds", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder holding the runs; RUNS.md goes there")
    parser.add_argument("--runs", nargs="+", required=True, help="swarm-benchmarl --evaluate folders inside --out")
    parser.add_argument("--title", default="BenchMARL MAPPO over training seeds", help="the report's heading")
    args = parser.parse_args(argv)
    runs = [args.out / name for name in args.runs]
    try:
        for run in runs:
            link_lines(run)
    except ValueError as err:
        parser.error(str(err))
    code = multirun.main(["--out", str(args.out), "--runs", *args.runs, "--title", args.title, "--report-only"])
    plot_curves(runs, args.out / "learning_curves.png", args.title)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
