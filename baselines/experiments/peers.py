"""``swarm-peers``: navground's behaviours on our layouts, snapped, shielded and continuous (SPEC section 15).

Every peer controller (``orca``, ``hrvo``, ``social-force``, ``hl``: :mod:`baselines.peers`) runs in
three actuations on each condition:

- ``motions``: the controller through the evaluator, its commands snapped to the finite motion set;
- ``shield``: the same behind the shield (``swarm-eval --shield``);
- ``continuous``: the commands applied as they are through the exact unicycle, the reference of
  what the finite motions cost (:mod:`baselines.peers_continuous`).

The conditions are those of the other experiments: the thesis layout (no disturbance; under the
multiplicative disturbance of the seed's figs. 4 and 5, bounded and Gaussian 0.4, over
disturbance seeds), the generated thesis-like layouts of ``swarm-thesis``, the held-out random
layouts of ``swarm-rl-comparison`` and teams of 12 and 24 robots (``results/scaling``'s
generator, ``obstacles = N / 6``). ``--scenario NAME`` (repeatable, ranges allowed) runs them on
any other layouts instead.

Examples::

    swarm-peers                                   # rebuild results/peers
    swarm-peers --resume --report-only            # the report from the committed lines
    swarm-peers --scenario "random:N=4,obstacles=3,seed=5..9" --out /tmp/peers

Each condition's episode lines go to ``OUT/<condition>.jsonl.gz`` (``swarm-eval-episode/1``; the
continuous ones carry ``"actuation": "continuous"``), the table to ``OUT/peers.md``
(:mod:`baselines.experiments.peers_report`), one line per invocation to ``OUT/runs.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

from baselines.experiments.peers_report import ACTUATIONS, write_report
from baselines.peers import BEHAVIOURS
from swarm_env.evaluation.actuation import continuous_key, runner_and_key
from swarm_env.evaluation.sweep import EpisodeTask, grid, read_lines, run_sweep
from swarm_env.scenario import expand_scenarios
from swarm_env.validation import check_int

DEFAULT_OUT = Path("results/peers")
MULTIPLICATIVE = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}
GAUSSIAN = {"disturbance": "multiplicative", "distribution": "gaussian", "magnitude": 0.4}
#: The held-out layouts of the RL comparison (train/comparison.py), as a generator range.
HELDOUT_FIRST = 1_000_000_000
#: (condition, peer) cells left out, and why (the report prints the reason in their row).
NOT_RUN = {
    ("team24", "social-force"): "not run: navground's social force is pure Python, about 110 ms per team step at "
    "N = 24 on this machine, so three actuations of 1500 steps take about 8 minutes per layout",
}


@dataclass(frozen=True)
class Condition:
    """Where the peers run: a scenario name (ranges allowed), the env seeds, the disturbance overrides."""

    key: str
    text: str
    scenario: str
    seeds: tuple[int, ...] = (0,)
    overrides: dict[str, Any] = field(default_factory=dict)

    def tasks(self, controllers: list[str], wrapper: str | None, max_steps: int | None) -> list[EpisodeTask]:
        """The episodes of ``controllers`` on this condition, as ``swarm-eval`` builds them (same keys).

        The cells of :data:`NOT_RUN` are left out.
        """
        groups = [(self.scenario, expand_scenarios(self.scenario))]
        chosen = [name for name in controllers if (self.key, name) not in NOT_RUN]
        return grid(chosen, groups, self.seeds, lambda _: {}, self.overrides, max_steps, wrapper)

    def keys(self, controllers: list[str], actuation: str, max_steps: int | None) -> set[str]:
        """The line keys of ``actuation`` on this condition (what the report counts)."""
        tasks = self.tasks(controllers, "shield" if actuation == "shield" else None, max_steps)
        return {continuous_key(t) if actuation == "continuous" else t.key for t in tasks}


def conditions(layouts: int, heldout: int, seeds: int, team12: int, team24: int) -> list[Condition]:
    """The standard conditions, cheapest first; a count of 0 leaves its condition out."""
    out = [Condition("thesis", "thesis layout, no disturbance", "thesis")]
    if layouts:
        out.append(Condition("thesis_like", f"{layouts} thesis-like layouts", f"thesis_like:seed=0..{layouts - 1}"))
    if seeds:
        out.append(
            Condition("thesis_mult", f"thesis, multiplicative bounded 0.4, {seeds} seeds", "thesis",
                      tuple(range(seeds)), MULTIPLICATIVE)
        )  # fmt: skip
        out.append(
            Condition("thesis_gauss", f"thesis, multiplicative Gaussian 0.4, {seeds} seeds", "thesis",
                      tuple(range(seeds)), GAUSSIAN)
        )  # fmt: skip
    if heldout:
        last = HELDOUT_FIRST + heldout - 1
        which = "the 100" if heldout == 100 else f"the first {heldout} of the 100"
        out.append(
            Condition("heldout", f"{which} held-out random layouts (N = 3, 2 obstacles)",
                      f"random:N=3,obstacles=2,seed={HELDOUT_FIRST}..{last}")
        )  # fmt: skip
    for n, count in ((12, team12), (24, team24)):
        if count:
            out.append(
                Condition(f"team{n}", f"random layouts of {n} robots and {n // 6} obstacles ({count})",
                          f"random:N={n},obstacles={n // 6},seed=0..{count - 1}")
            )  # fmt: skip
    return out


def custom_conditions(names: list[str]) -> list[Condition]:
    """One condition per ``--scenario`` name (seed 0), keyed ``custom0``, ``custom1``, ..."""
    return [Condition(f"custom{i}", name, name) for i, name in enumerate(names)]


def run_condition(
    condition: Condition,
    controllers: list[str],
    actuations: list[str],
    out: Path,
    max_steps: int | None,
    show_progress: bool | None,
) -> int:
    """Run the missing episodes of ``condition`` into ``out/<key>.jsonl.gz``; the number run."""
    path = out / f"{condition.key}.jsonl.gz"
    done = {line["key"] for line in read_lines(path)}
    ran = 0
    for actuation in actuations:
        tasks = condition.tasks(controllers, "shield" if actuation == "shield" else None, max_steps)
        continuous = actuation == "continuous"
        ran += sum((continuous_key(t) if continuous else t.key) not in done for t in tasks)
        # the continuous reference through the same sweep as swarm-eval --actuation continuous: the same lines
        how = runner_and_key("continuous" if continuous else "motions")
        run_sweep(tasks, workers=1, results=path, resume=True, show_progress=show_progress, **how)
    return ran


def run(
    out: Path,
    chosen: list[Condition],
    controllers: list[str],
    actuations: list[str],
    resume: bool = False,
    report_only: bool = False,
    max_steps: int | None = None,
    quiet: bool = False,
) -> Path:
    """Run (or resume) every condition, then write ``out/peers.md``; its path.

    Raises:
        ValueError: an unknown controller or actuation, or lines already there without ``resume``.
    """
    for name in controllers:
        if name not in BEHAVIOURS:
            raise ValueError(f"controllers: expected names among {sorted(BEHAVIOURS)}, got {name!r}")
    for name in actuations:
        if name not in ACTUATIONS:
            raise ValueError(f"actuations: expected names among {list(ACTUATIONS)}, got {name!r}")
    if max_steps is not None:
        check_int("max_steps", max_steps, 1)
    out.mkdir(parents=True, exist_ok=True)
    if not report_only:
        if not resume:
            held = [c.key for c in chosen if (out / f"{c.key}.jsonl.gz").exists()]
            if held:
                raise ValueError(f"out: {out} already holds lines of {held}; pass --resume to continue them")
        started, load, wall = time.perf_counter(), os.getloadavg()[0], time.time()
        entry: dict[str, Any] = {"conditions": {}}
        for condition in chosen:
            t0 = time.perf_counter()
            ran = run_condition(condition, controllers, actuations, out, max_steps, False if quiet else None)
            entry["conditions"][condition.key] = {"episodes_run": ran, "seconds": round(time.perf_counter() - t0, 1)}
        entry.update(seconds=round(time.perf_counter() - started, 1), workers=1, navground=version("navground"))
        when = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(wall))
        entry.update(actuations=actuations, controllers=controllers, started=when)
        entry["load"] = [round(load, 2), round(os.getloadavg()[0], 2)]
        with (out / "runs.jsonl").open("a") as handle:
            handle.write(json.dumps(entry) + "\n")
    expected = {c.key: set().union(*(c.keys(controllers, a, max_steps) for a in actuations)) for c in chosen}
    return write_report(out, chosen, controllers, actuations, expected, NOT_RUN)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="swarm-peers", description="navground's behaviours on our layouts: snapped, shielded, continuous."
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)")
    parser.add_argument("--controllers", default=",".join(BEHAVIOURS), help="peers to run (default: %(default)s)")
    parser.add_argument("--actuations", default=",".join(ACTUATIONS), help="actuations to run (default: %(default)s)")
    parser.add_argument("--layouts", type=int, default=20, help="thesis-like layouts, 0 for none (default: 20)")
    parser.add_argument("--heldout", type=int, default=100, help="held-out layouts (of 100), 0 for none (default: 100)")
    parser.add_argument("--seeds", type=int, default=10, help="disturbance seeds on the thesis layout (default: 10)")
    parser.add_argument("--team12", type=int, default=5, help="layouts of 12 robots (default: 5)")
    parser.add_argument("--team24", type=int, default=3, help="layouts of 24 robots (default: 3)")
    parser.add_argument(
        "--scenario", action="append", help="run on these layouts instead of the standard conditions (repeatable)"
    )
    parser.add_argument("--resume", action="store_true", help="continue from the lines in OUT (default: a fresh OUT)")
    parser.add_argument("--report-only", action="store_true", help="only rewrite peers.md from the lines in OUT")
    parser.add_argument("--max-steps", type=int, help="cap on the episode length (default: the scenario's)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    try:
        for name in ("layouts", "heldout", "seeds", "team12", "team24"):
            check_int(name, getattr(args, name), 0)
        if args.heldout > 100:
            raise ValueError(f"heldout: there are 100 held-out layouts, got {args.heldout}")
        chosen = (
            custom_conditions(args.scenario)
            if args.scenario
            else conditions(args.layouts, args.heldout, args.seeds, args.team12, args.team24)
        )
        path = run(
            args.out,
            chosen,
            [c.strip() for c in args.controllers.split(",") if c.strip()],
            [a.strip() for a in args.actuations.split(",") if a.strip()],
            resume=args.resume or args.report_only,
            report_only=args.report_only,
            max_steps=args.max_steps,
            quiet=args.quiet,
        )
    except ValueError as err:
        print(f"swarm-peers: error: {err}", file=sys.stderr)
        return 2
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
