"""``swarm-ablation``: which half of the robust MPC's design stalls it?

The robust MPC of section 3.2 changes two things against the nominal one: the worst-case stage
cost (13) and the constraint tightening (14). This command runs each half alone, both together,
with and without the geodesic terminal cost, and at longer horizons, under bounded
multiplicative disturbances of magnitude 0.4, on the thesis layout (``--seeds`` disturbance
seeds) and on generated thesis-like layouts (one seed each; how many: :attr:`Config.layouts`,
or ``--layouts`` for every config), through the sweep runner. Every finished episode is
appended to ``OUT/episodes.jsonl.gz`` and a rerun resumes from it, so the command can be
stopped and continued; ``OUT/seconds.txt`` keeps the wall seconds per episode of each config
as measured when it ran, and ``--report-only`` rewrites ``OUT/ablation.md`` and
``OUT/ablation.png`` from the lines alone. ``OUT`` is ``results/ablation`` unless ``--out``
says otherwise::

    swarm-ablation                                   # every config, resumable: the committed results/ablation
    swarm-ablation --configs full,tightening_only    # a subset, in that order
    python -m baselines.experiments.ablation --report-only
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_env.evaluation.report import summarize
from swarm_env.evaluation.stats import format_rate, rates_differ, wilson_interval
from swarm_env.evaluation.sweep import EpisodeTask, LineWriter, read_lines, run_sweep
from swarm_env.scenario import expand_scenarios

DISTURBANCE = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}
#: Where the committed results lie (relative to the repository root, where the command runs).
DEFAULT_OUT = Path("results/ablation")


@dataclass(frozen=True)
class Config:
    """One robust-MPC variant: a label, the settings it runs with, and its generated layouts by default."""

    key: str
    text: str
    settings: dict[str, Any] = field(default_factory=dict)
    #: Generated layouts unless ``--layouts`` says otherwise: the two halves against the full design on all of them,
    #: the variants of horizon and terminal cost on the thesis layout alone (each costs up to 1.4 s an episode).
    layouts: int = 0


#: In the order they run (most telling first), so a stopped run has the main comparison.
CONFIGS = (
    Config("full", "full robust: cost (13) + tightening (14), N_p = 8", {}, 100),
    Config("tightening_only", "tightening (14), nominal cost (9), N_p = 8", {"cost": "nominal"}, 100),
    Config("cost_only", "worst-case cost (13), no tightening, N_p = 8", {"tightening": False}, 100),
    Config("full_terminal", "full robust + terminal cost, N_p = 8", {"terminal_cost": True}),
    Config(
        "tightening_only_terminal",
        "tightening only + terminal cost, N_p = 8",
        {"cost": "nominal", "terminal_cost": True},
    ),
    Config("cost_only_terminal", "cost only + terminal cost, N_p = 8", {"tightening": False, "terminal_cost": True}),
    Config("full_h16", "full robust, N_p = 16, blocking 2", {"horizon": 16, "blocking": 2}),
    Config(
        "tightening_only_h16",
        "tightening only, N_p = 16, blocking 2",
        {"cost": "nominal", "horizon": 16, "blocking": 2},
    ),
    Config("full_h12", "full robust, N_p = 12, blocking 2", {"horizon": 12, "blocking": 2}),
    Config(
        "tightening_only_h12",
        "tightening only, N_p = 12, blocking 2",
        {"cost": "nominal", "horizon": 12, "blocking": 2},
    ),
)
BY_KEY = {c.key: c for c in CONFIGS}
#: The configs of the committed results (``--configs all`` adds the tightening-only runs at N_p = 12 and 16).
DEFAULT_CONFIGS = tuple(k for k in BY_KEY if k not in ("tightening_only_h16", "tightening_only_h12"))


def tasks_for(config: Config, seeds: int, layouts: int) -> list[EpisodeTask]:
    """The thesis layout over ``seeds`` seeds, then ``layouts`` thesis-like layouts with seed 0."""
    thesis = [
        EpisodeTask("robust", "thesis", "thesis", s, dict(config.settings), dict(DISTURBANCE)) for s in range(seeds)
    ]
    group = f"thesis_like:seed=0..{layouts - 1}"
    generated = [
        EpisodeTask("robust", name, group, 0, dict(config.settings), dict(DISTURBANCE))
        for name in (expand_scenarios(group) if layouts else [])
    ]
    return thesis + generated


def _groups(lines: list[dict[str, Any]], config: Config) -> dict[str, list[dict[str, Any]]]:
    """Lines of one config, by layout group (``thesis``, ``thesis_like``)."""
    out: dict[str, list[dict[str, Any]]] = {}
    for line in lines:
        if line["controller"] == "robust" and line["settings"] == config.settings and line["overrides"] == DISTURBANCE:
            out.setdefault("thesis" if line["scenario"] == "thesis" else "thesis_like", []).append(line)
    return out


def _counts(records: list[dict[str, Any]]) -> dict[str, int]:
    s = summarize(records)
    return {
        "n": s["episodes"],
        "success": s["success_count"],
        "parked": s["parked_count"],
        "collision": s["collision_count"],
    }


def report(out: Path, lines: list[dict[str, Any]], seconds: dict[str, float]) -> str:
    """``ablation.md``: one row per (config, layouts), rates as ``k/n [Wilson 95 %]``, tests against full robust."""
    rows = [
        "| config | layouts | episodes | success | parked | collisions | median parked step | fallbacks "
        "| wall s per episode (all workers) |",
        "|" + "---|" * 9,
    ]
    counts: dict[tuple[str, str], dict[str, int]] = {}
    for config in CONFIGS:
        for group, records in sorted(_groups(lines, config).items()):
            s = summarize(records)
            c = counts[config.key, group] = _counts(records)
            per = f"{seconds[config.key]:.2f}" if config.key in seconds else "—"
            parked = "—" if s["median_parked_step"] is None else f"{s['median_parked_step']:.0f}"
            rows.append(
                f"| {config.text} | {group} | {c['n']} | {format_rate(c['success'], c['n'])} "
                f"| {format_rate(c['parked'], c['n'])} | {format_rate(c['collision'], c['n'])} "
                f"| {parked} | {s['fallbacks']} | {per} |"
            )
    tests = [
        "| config | layouts | rate | this | full robust | differ? (Wilson overlap or two-proportion test, 5 %) |",
        "|" + "---|" * 6,
    ]
    for (key, group), c in counts.items():
        base = counts.get(("full", group))
        if key == "full" or base is None:
            continue
        for rate in ("parked", "collision"):
            verdict = "**yes**" if rates_differ(c[rate], c["n"], base[rate], base["n"]) else "no"
            tests.append(
                f"| {BY_KEY[key].text} | {group} | {rate} | {c[rate]}/{c['n']} | {base[rate]}/{base['n']} | {verdict} |"
            )
    _figure(out / "ablation.png", counts)
    return (
        "\n".join(rows)
        + "\n\nEach variant against the full robust MPC on the same layouts:\n\n"
        + "\n".join(tests)
        + "\n"
    )


def _figure(path: Path, counts: dict[tuple[str, str], dict[str, int]]) -> None:
    """Parked and collision rates with Wilson 95 % bars, one bar pair per config and layout group."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.8), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    keys = [c.key for c in CONFIGS if any((c.key, g) in counts for g in ("thesis", "thesis_like"))]
    for ax, rate in zip(axes, ("parked", "collision"), strict=True):
        for offset, group, colour in ((-0.2, "thesis", "tab:blue"), (0.2, "thesis_like", "tab:orange")):
            for y, key in enumerate(keys):
                c = counts.get((key, group))
                if c is None:
                    continue
                lo, hi = wilson_interval(c[rate], c["n"])
                p = c[rate] / c["n"]
                ax.errorbar(
                    p,
                    y + offset,
                    xerr=[[max(p - lo, 0.0)], [max(hi - p, 0.0)]],
                    fmt="o",
                    color=colour,
                    capsize=3,
                    label=f"{group} (n = {c['n']})" if y == 0 else None,
                )
        ax.set_xlim(-0.02, 1.02)
        ax.set_xlabel(f"{rate} rate (Wilson 95 %)")
        ax.grid(axis="x", alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axes[0].set_yticks(range(len(keys)), [BY_KEY[k].text for k in keys], fontsize=8)
    axes[0].invert_yaxis()
    fig.suptitle("Robust MPC ablation, thesis robots, bounded multiplicative disturbance 0.4")
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    """Run the configs not yet in ``OUT/episodes.jsonl.gz`` (unless ``--report-only``), then write the report."""
    parser = argparse.ArgumentParser(prog="swarm-ablation", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=100, help="disturbance seeds on the thesis layout (default: 100)")
    parser.add_argument(
        "--layouts",
        type=int,
        help="generated thesis-like layouts of every config (default: 100 for full, tightening_only and cost_only, "
        "0 for the others)",
    )
    parser.add_argument(
        "--configs",
        default=",".join(DEFAULT_CONFIGS),
        help="comma-separated config keys, run in that order, or 'all' (default: %(default)s)",
    )
    parser.add_argument("--workers", type=int, help="processes (default: every core)")
    parser.add_argument("--report-only", action="store_true", help="rewrite the report from episodes.jsonl.gz only")
    parser.add_argument(
        "--reuse",
        type=Path,
        help="another results file (e.g. swarm-thesis's episodes.jsonl.gz) whose lines of the same tasks count as run",
    )
    args = parser.parse_args(argv)
    keys = list(BY_KEY) if args.configs == "all" else [k for k in args.configs.split(",") if k]
    unknown = [k for k in keys if k not in BY_KEY]
    if unknown:
        parser.error(f"--configs: unknown {unknown}; expected some of {list(BY_KEY)}")
    results = args.out / "episodes.jsonl.gz"
    timing = args.out / "seconds.txt"  # wall seconds per episode of each config, as measured when it ran
    seconds = (
        dict((k, float(v)) for k, v in (line.split() for line in timing.read_text().splitlines()))
        if timing.exists()
        else {}
    )
    if not args.report_only:
        args.out.mkdir(parents=True, exist_ok=True)
        for key in keys:
            config = BY_KEY[key]
            tasks = tasks_for(config, args.seeds, config.layouts if args.layouts is None else args.layouts)
            if args.reuse is not None:
                _reuse(args.reuse, results, tasks)
            todo = len(tasks) - len({line["key"] for line in read_lines(results)} & {t.key for t in tasks})
            t0 = time.perf_counter()
            run_sweep(tasks, workers=args.workers, results=results, resume=True)
            if todo:
                seconds[key] = (time.perf_counter() - t0) / todo
                timing.write_text("".join(f"{k} {v:.4f}\n" for k, v in seconds.items()))
    lines = read_lines(results)
    table = report(args.out, lines, seconds)
    (args.out / "ablation.md").write_text(_header(lines) + table)
    print(table)
    return 0


def _reuse(source: Path, results: Path, tasks: list[EpisodeTask]) -> None:
    """Append to ``results`` the lines of ``source`` for ``tasks`` it lacks: same key, same episode, any run."""
    have = {line["key"] for line in read_lines(results)}
    wanted = {t.key for t in tasks} - have
    with LineWriter(results) as writer:
        for line in read_lines(source):
            if line["key"] in wanted:
                writer.write(line)
                wanted.discard(line["key"])


def _header(lines: list[dict[str, Any]]) -> str:
    """What the report covers: the design, the configs that ran and those that did not."""
    ran = [c for c in CONFIGS if _groups(lines, c)]
    missing = [c for c in CONFIGS if c not in ran]
    text = [
        "# Robust MPC ablation: worst-case cost (13) and tightening (14), each alone",
        "",
        "Generated by `swarm-ablation` from `episodes.jsonl.gz` (one line per episode; a rerun resumes). "
        "Bounded multiplicative disturbance, magnitude 0.4, the seed's fig. 4 setting. Layouts: `thesis` (our "
        "layout, disturbance seeds 0..n-1) and `thesis_like` (generated layouts `thesis_like:seed=0..L-1`, seed 0 "
        "each). Rates are `k/n` with the Wilson 95 % interval. Success: every robot parked and no collision; "
        "parked: every robot parked by the end (collisions or not). Two rates are called different only where "
        "`swarm_env.evaluation.stats.rates_differ` says so (non-overlapping Wilson intervals or a pooled "
        "two-proportion z-test at 5 %).",
        "",
        "Ran: " + "; ".join(f"{c.text} (`{c.key}`)" for c in ran) + ".",
    ]
    if missing:
        text.append("Not run: " + "; ".join(c.text for c in missing) + ".")
    return "\n".join(text) + "\n\n![ablation](ablation.png)\n\n"


if __name__ == "__main__":
    raise SystemExit(main())
