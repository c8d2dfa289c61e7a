"""Standoffs of the distributed MPC: the protocol alone against the protocol with the joint sub-problem.

Two sweeps through the sweep runner, no disturbance, one episode per layout, the scenario's
1,500 steps:

- **the choice of ``K``** (:attr:`baselines.distributed.DistributedSettings.stall_steps`):
  every value of :data:`STALL_STEPS` on the development layouts
  ``random:N=24,obstacles={6,8},seed=200..209``;
- **the measurement**: the protocol alone (``stall_steps = 0``) and the default controller on
  the held-out layouts ``random:N=24,obstacles={6,8},seed=100..139`` (seeds no test and not the
  scaling study use), and the centralised nominal MPC on those the default leaves unparked.

Every finished episode is appended to ``OUT/<sweep>.jsonl.gz`` and a rerun resumes from the
lines there; ``OUT/deadlock.md`` is written from the lines alone (``--report-only``). ``OUT`` is
``results/distributed`` unless ``--out`` says otherwise. From the repository root::

    python -m baselines.experiments.deadlock                  # both sweeps, resumable, then the report
    python -m baselines.experiments.deadlock --report-only
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.report import summarize
from swarm_env.evaluation.stats import format_rate
from swarm_env.evaluation.sweep import EpisodeTask, read_lines, run_sweep

DEFAULT_OUT = Path("results/distributed")
OBSTACLES = (6, 8)
HELD_OUT = range(100, 140)
DEVELOPMENT = range(200, 210)
#: The settings tried on the development layouts: values of ``K`` (0: no detection, the protocol alone).
CHOICES = ({"stall_steps": 0}, {"stall_steps": 30}, {"stall_steps": 100}, {"stall_steps": 300})
#: The controller the measurement compares, by label: its settings.
CONFIGS = {"protocol alone (stall_steps = 0)": {"stall_steps": 0}, "with the joint sub-problem (default)": {}}


def layouts(obstacles: int, seeds: range) -> list[str]:
    return [f"random:N=24,obstacles={obstacles},seed={seed}" for seed in seeds]


def _tasks(controller: str, names: list[str], group: str, settings: dict[str, Any]) -> list[EpisodeTask]:
    return [EpisodeTask(controller, name, group, 0, dict(settings)) for name in names]


def choice_tasks() -> list[EpisodeTask]:
    """The development sweep: each of :data:`CHOICES` on every development layout."""
    return [
        task
        for settings in CHOICES
        for obstacles in OBSTACLES
        for task in _tasks("distributed", layouts(obstacles, DEVELOPMENT), f"obstacles={obstacles}", settings)
    ]


def measurement_tasks() -> list[EpisodeTask]:
    """The held-out sweep: each of :data:`CONFIGS` on every held-out layout."""
    return [
        task
        for settings in CONFIGS.values()
        for obstacles in OBSTACLES
        for task in _tasks("distributed", layouts(obstacles, HELD_OUT), f"obstacles={obstacles}", settings)
    ]


def centralised_tasks(lines: list[dict[str, Any]]) -> list[EpisodeTask]:
    """The centralised nominal MPC on the held-out layouts the default distributed controller leaves unparked."""
    failed = sorted({line["scenario"] for line in lines if line["settings"] == {} and not line["success"]})
    return [EpisodeTask("nominal", name, name, 0) for name in failed]


def _row(label: str, lines: list[dict[str, Any]]) -> str:
    s = summarize(lines)
    n = len(lines)
    parked = [line["parked_step"] for line in lines if line["parked_step"] is not None]
    share = np.mean([np.mean(np.asarray(line["final_distance"]) <= 0.05) for line in lines])
    standoffs = sum(line.get("standoffs", 0) for line in lines)
    joint = sum(line.get("standoff_steps", 0) for line in lines)
    return (
        f"| {label} | {format_rate(s['success_count'], n)} | {format_rate(s['collision_count'], n)} | "
        f"{np.median(parked) if parked else '—'} | {100 * share:.1f} % | {standoffs} | {joint} | "
        f"{s['solve_time_ms_median']:.1f} | {s['solve_time_ms_p95']:.1f} | {s['solve_time_ms_max']:.0f} |"
    )


HEADER = (
    "| controller | success [95 % CI] | collision [95 % CI] | median steps to park | robots parked | "
    "standoffs | joint steps | median step (ms) | p95 step (ms) | max step (ms) |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def report(out: Path) -> str:
    """The markdown report from the lines in ``out``."""
    choice = _lines(out / "stall_steps.jsonl.gz", choice_tasks())
    held = _lines(out / "episodes.jsonl.gz", measurement_tasks())
    nominal = _lines(out / "nominal.jsonl.gz", centralised_tasks(held))
    text = [
        "# Stalled robots of the distributed MPC",
        "",
        "Written by `python -m baselines.experiments.deadlock` from the episode lines in this folder.",
        "Generated layouts of 24 robots, the generator's default arena, no disturbance, one episode each,",
        "the scenario's 1,500 steps; success: every robot parked, no collision. Step times are wall-clock",
        "per team step on 2 cores shared with other work.",
        "",
    ]
    for obstacles in OBSTACLES:
        group = f"obstacles={obstacles}"
        text += [f"## Held-out layouts `random:N=24,obstacles={obstacles},seed=100..139`", "", HEADER]
        for label, settings in CONFIGS.items():
            rows = [line for line in held if line["group"] == group and line["settings"] == settings]
            if rows:
                text.append(_row(label, rows))
        text.append("")
    if held:
        text += _paired(held, nominal)
    if choice:
        text += [
            "## The choice of `K` (`stall_steps`) on the development layouts `seed=200..209`",
            "",
            HEADER.replace("| controller |", "| settings |"),
        ]
        for settings in CHOICES:
            for obstacles in OBSTACLES:
                group = f"obstacles={obstacles}"
                rows = [line for line in choice if line["settings"] == settings and line["group"] == group]
                if rows:
                    label = ", ".join(f"{k} = {v}" for k, v in settings.items())
                    text.append(_row(f"{label}; {obstacles} obstacles", rows))
        text.append("")
    return "\n".join(text) + "\n"


def _paired(held: list[dict[str, Any]], nominal: list[dict[str, Any]]) -> list[str]:
    """Layout by layout: what the joint sub-problem changed, and the layouts it still leaves unparked."""
    before = {line["scenario"]: line for line in held if line["settings"] == {"stall_steps": 0}}
    after = {line["scenario"]: line for line in held if line["settings"] == {}}
    both = sorted(before.keys() & after.keys(), key=lambda name: (len(name), name))
    fixed = [name for name in both if after[name]["success"] and not before[name]["success"]]
    broken = [name for name in both if before[name]["success"] and not after[name]["success"]]
    same = [name for name in both if after[name]["steps"] == before[name]["steps"] and "standoffs" in after[name]]
    untouched = [name for name in same if after[name]["standoffs"] == 0]
    text = [
        "## Layout by layout",
        "",
        f"- a success with the joint sub-problem, not with the protocol alone: {len(fixed)} of {len(both)}"
        + (f" (obstacles/seed: {', '.join(_seed(n) for n in fixed)})" if fixed else ""),
        f"- a success with the protocol alone, not with the joint sub-problem: {len(broken)}"
        + (f" ({', '.join(_seed(n) for n in broken)})" if broken else ""),
        f"- no stall detected (the protocol's episode, the same steps to park): {len(untouched)} of {len(both)}",
        "",
    ]
    failed = [name for name in both if not after[name]["success"]]
    if failed:
        central = {line["scenario"]: line for line in nominal}
        text += [
            "Layouts where the default does not succeed:",
            "",
            "| layout | outcome | standoffs | joint steps | protocol alone | centralised nominal MPC |",
            "|---|---|---|---|---|---|",
        ]
        for name in failed:
            line = after[name]
            text.append(
                f"| `{_short(name)}` | {_outcome(line)} | {line.get('standoffs', 0)} | {line.get('standoff_steps', 0)} "
                f"| {_outcome(before[name])} | {_outcome(central[name]) if name in central else 'not run'} |"
            )
        text.append("")
    return text


def _outcome(line: dict[str, Any]) -> str:
    """An episode in words: parked or not, and its collisions."""
    far = [f"{i} ({d:.2f} m)" for i, d in enumerate(line["final_distance"]) if d > 0.05]
    parked = f"parked at step {line['parked_step']}" if not far else "unparked: " + ", ".join(far)
    hits = line["collisions"]
    return parked + (f"; {hits} collision step(s), min robot clearance {line['min_robot_clearance']} m" if hits else "")


def _lines(path: Path, tasks: list[EpisodeTask]) -> list[dict[str, Any]]:
    """The lines of ``path`` that belong to ``tasks`` (a file may hold episodes of other sweeps)."""
    keys = {task.key for task in tasks}
    return [line for line in read_lines(path) if line["key"] in keys] if path.exists() else []


def _seed(name: str) -> str:
    """``"8/125"`` for ``random:N=24,obstacles=8,seed=125``."""
    fields = dict(field.split("=") for field in name.split(":", 1)[1].split(","))
    return f"{fields['obstacles']}/{fields['seed']}"


def _short(name: str) -> str:
    return name.replace("random:N=24,", "")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of the lines and the report")
    parser.add_argument("--workers", type=int, default=1, help="episodes in parallel (default: 1)")
    parser.add_argument("--report-only", action="store_true", help="rewrite the report from the lines there")
    parser.add_argument(
        "--sweeps", default="choice,measurement,nominal", help="which sweeps to run, in order (default: all three)"
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        for sweep in args.sweeps.split(","):
            if sweep == "measurement":
                tasks, path = measurement_tasks(), args.out / "episodes.jsonl.gz"
            elif sweep == "nominal":
                held = args.out / "episodes.jsonl.gz"
                tasks, path = (
                    centralised_tasks(read_lines(held) if held.exists() else []),
                    args.out / "nominal.jsonl.gz",
                )
            elif sweep == "choice":
                tasks, path = choice_tasks(), args.out / "stall_steps.jsonl.gz"
            else:
                raise ValueError(f"sweeps: expected measurement, nominal or choice, got {sweep!r}")
            run_sweep(tasks, workers=args.workers, results=path, resume=True)
    (args.out / "deadlock.md").write_text(report(args.out))
    print((args.out / "deadlock.md").read_text())


if __name__ == "__main__":
    main()
