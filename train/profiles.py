"""Performance profiles of learned policies over training seeds, several algorithms on one figure.

A run's score on a condition is its success rate there (the shared evaluator's lines, read by
:func:`train.multirun.run_cells`); an algorithm's performance profile at a threshold ``tau`` is
the fraction of its (run, condition) scores above ``tau`` (Agarwal et al., 2021, as rliable's
``create_performance_profile`` computes it), with a 95 % band from the stratified bootstrap
(runs resampled with replacement within each condition, as :func:`train.multirun.iqm_interval`
does). ``rliable.library``, which holds rliable's own profile, does not import here (its
``arch`` dependency fails under pandas 3), so the few lines are written here::

    python -m train.profiles --out results/learned_profile \\
        "DAgger=results/dagger:seed0,seed1,seed2" "DAgger + MaskablePPO=results/dagger_ft:seed0,seed1,seed2"

It writes ``OUT/profile.png`` and ``OUT/profile.md`` (the profile at ten thresholds with its band).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from train.comparison import CONDITIONS, parse_conditions
from train.multirun import BOOTSTRAP_REPS, BOOTSTRAP_SEED, run_cells, stratified_resamples

#: Thresholds of the table (the figure draws 201 from 0 to 1).
TABLE_TAUS = np.round(np.arange(0.0, 1.0, 0.1), 1)


def profile(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Fraction of the ``(runs, tasks)`` scores strictly above each threshold of ``taus``."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.size == 0:
        raise ValueError(f"scores: expected a (runs, tasks) matrix, got shape {scores.shape}")
    return (scores[..., None] > np.asarray(taus)).mean(axis=(0, 1))


def profile_band(
    scores: np.ndarray, taus: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED
) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the stratified-bootstrap 95 % band of :func:`profile` at each threshold."""
    curves = (stratified_resamples(scores, reps, seed)[..., None] > np.asarray(taus)).mean(axis=(1, 2))  # (reps, taus)
    lo, hi = np.percentile(curves, [2.5, 97.5], axis=0)
    return lo, hi


def success_scores(folder: Path, runs: list[str], conditions: list[str]) -> np.ndarray:
    """``(runs, conditions)`` success rates of the runs' lines in ``folder/RUN/comparison``.

    Raises:
        ValueError: a run has no line for a condition.
    """
    rows = []
    for run in runs:
        cells = run_cells(folder / run, conditions)
        empty = [condition for condition, lines in cells.items() if not lines]
        if empty:
            raise ValueError(f"runs: {str(folder / run)!r} has no episode line for {empty}")
        rows.append([np.mean([line["success"] for line in cells[condition]]) for condition in conditions])
    return np.asarray(rows)


def parse_algorithm(text: str) -> tuple[str, Path, list[str]]:
    """``NAME=FOLDER:RUN,RUN,...`` -> ``(name, folder, runs)``.

    Raises:
        ValueError: the text is not of that form.
    """
    name, _, rest = text.partition("=")
    folder, _, runs = rest.rpartition(":")
    if not name or not folder or not runs:
        raise ValueError(f"algorithm: expected NAME=FOLDER:RUN,RUN,..., got {text!r}")
    return name, Path(folder), [run for run in runs.split(",") if run]


def report(algorithms: dict[str, np.ndarray], conditions: list[str]) -> str:
    """The Markdown table: each algorithm's profile with its band at :data:`TABLE_TAUS`."""
    lines = [
        "# Performance profiles over training seeds",
        "",
        "Fraction of (run, condition) success rates above each threshold `tau`, with the stratified-bootstrap",
        f"95 % band ({BOOTSTRAP_REPS} resamples of the runs within each condition). Conditions: "
        + "; ".join(CONDITIONS[c].text for c in conditions)
        + ".",
        "",
        "| algorithm | runs | " + " | ".join(f"tau = {t:.1f}" for t in TABLE_TAUS) + " |",
        "|---|---|" + "---|" * len(TABLE_TAUS),
    ]
    for name, scores in algorithms.items():
        point, (lo, hi) = profile(scores, TABLE_TAUS), profile_band(scores, TABLE_TAUS)
        cells = [f"{p:.2f} [{a:.2f}, {b:.2f}]" for p, a, b in zip(point, lo, hi, strict=True)]
        lines.append(f"| {name} | {len(scores)} | " + " | ".join(cells) + " |")
    lines += ["", "Per-run success rates (Wilson 95 % intervals) are in each folder's `RUNS.md`.", ""]
    return "\n".join(lines)


def plot(algorithms: dict[str, np.ndarray], path: Path) -> None:
    """Each algorithm's profile as a step curve with its bootstrap band, into ``path``."""
    import matplotlib.pyplot as plt

    taus = np.linspace(0.0, 1.0, 201)
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name, scores in algorithms.items():
        (line,) = ax.step(taus, profile(scores, taus), where="post", label=f"{name} ({len(scores)} runs)")
        lo, hi = profile_band(scores, taus)
        ax.fill_between(taus, lo, hi, step="post", alpha=0.2, color=line.get_color())
    ax.set_xlabel("success rate tau")
    ax.set_ylabel("fraction of (run, condition) above tau")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m train.profiles", description=__doc__.split("\n\n")[0])
    parser.add_argument("algorithms", nargs="+", help="NAME=FOLDER:RUN,RUN,... (runs inside FOLDER)")
    parser.add_argument("--out", type=Path, required=True, help="folder for profile.md and profile.png")
    parser.add_argument("--conditions", default=",".join(CONDITIONS), help="comma list (default: %(default)s)")
    args = parser.parse_args(argv)
    conditions = parse_conditions(parser, args.conditions)
    try:
        algorithms = {}
        for text in args.algorithms:
            name, folder, runs = parse_algorithm(text)
            algorithms[name] = success_scores(folder, runs, conditions)
    except ValueError as error:
        parser.error(str(error))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "profile.md").write_text(report(algorithms, conditions))
    plot(algorithms, args.out / "profile.png")
    print(f"wrote {args.out / 'profile.md'} and {args.out / 'profile.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
