"""The table and the figure of a swarm-calibrate/1 report (:mod:`baselines.experiments.calibrate`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def format_report(report: dict[str, Any]) -> str:
    """A markdown table of a calibration report."""
    lines = [
        "| epsilon | quantile | constraints | max P(violation) | mean P | active | active mean P | Gaussian model "
        "| closed loop: violations / robot-steps | at active robot-steps |",
        "|" + "---|" * 10,
    ]
    for r in report["results"]:
        cl = r["closed_loop"]
        lines.append(
            f"| {r['epsilon']:g} | {r['quantile']} | {r['constraints']} | {_f(r['max_violation_probability'])} "
            f"| {_f(r['mean_violation_probability'])} | {r['active_constraints']} "
            f"| {_f(r['active_mean_violation_probability'])} | {_f(r['active_gaussian_model_probability'])} "
            f"| {cl['violations']} / {cl['robot_steps']} | {cl['active_violations']} / {cl['active_robot_steps']} |"
        )
    return "\n".join(lines)


def plot_report(report: dict[str, Any], path: str | Path) -> Path:
    """Measured violation probabilities against ``epsilon``: the largest over all constraints, the mean
    over active ones, and the Gaussian model's value for those, beside the design line ``P = epsilon``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    results = report["results"]
    eps = [r["epsilon"] for r in results]
    fig = Figure(figsize=(5.2, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot([0, max(eps)], [0, max(eps)], color="black", lw=0.8, label="design bound P = epsilon")
    ax.plot(eps, [r["max_violation_probability"] for r in results], "o-", label="largest, all constraints")
    active = [(r["epsilon"], r["active_mean_violation_probability"], r["active_gaussian_model_probability"])
              for r in results if r["active_constraints"]]  # fmt: skip
    if active:
        e, measured, model = zip(*active, strict=True)
        ax.plot(e, measured, "s--", label="mean over active constraints")
        ax.plot(e, model, "x:", color="gray", label="Gaussian model, same constraints")
    ax.set_xlabel("epsilon")
    ax.set_ylabel("violation probability (Monte Carlo)")
    ax.set_title(f"{report['scenario']}, {results[0]['quantile']} tightening, {results[0]['samples']} samples / state")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return Path(path)


def _f(x: float | None) -> str:
    return "—" if x is None else f"{x:.4f}"
