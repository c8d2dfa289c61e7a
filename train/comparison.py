"""``swarm-rl-comparison``: the learned policies against the MPCs, every row through the shared evaluator.

Three conditions (:data:`CONDITIONS`): the thesis layout without disturbance (seeds 0..9), the
thesis layout under the seed's multiplicative bounded 0.4 (seeds 0..99) and 100 held-out
random layouts. Each :class:`Sweep` is one ``swarm-eval`` sweep appended, one line per
episode, to ``OUT/comparison/<condition>[.<tag>].jsonl.gz``; a rerun skips the episodes the
condition's files already hold, so the command resumes and, with every line there, runs
nothing. The report, ``OUT/COMPARISON.md``, is computed from the lines alone: rates over
episodes with their Wilson 95 % interval and count (``format_rate``); two rates are called
different only where :func:`swarm_env.evaluation.stats.rates_differ` says so.

Within one folder a controller name stands for one policy (the report's rows are names), so an
episode is identified by its controller's name, not by the path its model was read from:
evaluating another model means another ``--out``. :func:`evaluate_mappo` runs the BenchMARL
reference policy the same way (``swarm-benchmarl --evaluate``)::

    swarm-rl-comparison                        # the committed results/rl: resumes, then writes COMPARISON.md
    swarm-rl-comparison --report-only          # COMPARISON.md from the lines alone
    python -m train.comparison --out /tmp/rl --conditions thesis --controllers nominal,ppo --max-steps 20
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.registry import split_name
from swarm_env.evaluation.report import build_result
from swarm_env.evaluation.runner import describe_disturbance
from swarm_env.evaluation.stats import format_rate, rates_differ, wilson_interval
from swarm_env.evaluation.sweep import EpisodeTask, build, grid, read_lines, run_sweep
from swarm_env.scenario import expand_scenarios, load_scenario

#: Where the committed results lie (relative to the repository root, where the command runs).
DEFAULT_OUT = Path("results/rl")
PPO_MODEL = "results/rl/model.zip"
MASKABLE_MODEL = "results/rl/maskable/model.zip"
MULTIPLICATIVE = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}
HELDOUT = "random:N=3,obstacles=2,seed=1000000000..1000000099"
#: The report's rows, in order: controller names, ``+ shield`` where the shield wraps one.
ORDER = (
    "ppo",
    "ppo + shield",
    "maskable-ppo",
    "maskable-ppo + shield",
    "nominal",
    "robust",
    "stochastic",
    "tube",
    "greedy",
    "random + shield",
)
#: (condition, controller) cells that cannot be run, and why.
NOT_APPLICABLE = {("thesis_mult", "tube"): "n/a: no bounded R_M under multiplicative 0.4"}


@dataclass(frozen=True)
class Condition:
    """Where the controllers are compared: a scenario (or a range of layouts), its seeds, the disturbance."""

    text: str
    scenario: str
    seeds: tuple[int, ...]
    overrides: dict[str, Any] = field(default_factory=dict)


CONDITIONS = {
    "thesis": Condition("thesis, no disturbance", "thesis", tuple(range(10))),
    "thesis_mult": Condition("thesis, multiplicative bounded 0.4", "thesis", tuple(range(100)), MULTIPLICATIVE),
    "heldout": Condition("100 held-out random layouts (N = 3, 2 obstacles)", HELDOUT, (0,)),
}


@dataclass(frozen=True)
class Sweep:
    """One sweep of the comparison: controllers behind one wrapper on one condition, into one file.

    Attributes:
        condition: a key of :data:`CONDITIONS`.
        controllers: controller names as ``swarm-eval`` takes them (``ppo:PATH``).
        wrapper: ``"shield"`` or ``None``.
        tag: the file is ``<condition>.<tag>.jsonl.gz`` (``<condition>.jsonl.gz`` when empty).
        settings: controller settings given to every controller of the sweep.
        seeds: in place of the condition's seeds (``None``: the condition's).
    """

    condition: str
    controllers: tuple[str, ...]
    wrapper: str | None = None
    tag: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    seeds: tuple[int, ...] | None = None

    def file(self, folder: Path) -> Path:
        """Where the sweep's lines go in ``folder``."""
        return folder / ".".join(filter(None, (self.condition, self.tag, "jsonl.gz")))

    def tasks(self, max_steps: int | None) -> list[EpisodeTask]:
        """The episodes, as ``swarm-eval`` builds them from the same flags (same keys, same lines)."""
        condition = CONDITIONS[self.condition]
        groups = [(condition.scenario, expand_scenarios(condition.scenario))]
        seeds = condition.seeds if self.seeds is None else self.seeds
        return grid(
            self.controllers, groups, seeds, lambda _: dict(self.settings), condition.overrides, max_steps,
            self.wrapper,
        )  # fmt: skip


def sweeps(ppo: str = PPO_MODEL, maskable: str = MASKABLE_MODEL) -> list[Sweep]:
    """Every sweep of the comparison, cheapest first within each condition: the MPCs, then the learned policies."""
    mpc = [
        Sweep("thesis", ("nominal", "robust", "stochastic", "tube", "greedy")),
        Sweep("thesis", ("random",), "shield"),
        Sweep("thesis_mult", ("nominal", "stochastic", "greedy")),
        Sweep("thesis_mult", ("random",), "shield"),
        Sweep("thesis_mult", ("robust",)),
        Sweep("heldout", ("nominal", "stochastic", "greedy")),
        Sweep("heldout", ("random",), "shield"),
        Sweep("heldout", ("robust",)),
        Sweep("heldout", ("tube",)),
    ]
    learned = [
        Sweep(condition, (f"{name}:{model}",), wrapper, tag)
        for name, model, tag in (("ppo", ppo, "rl"), ("maskable-ppo", maskable, "mppo"))
        for wrapper in (None, "shield")
        for condition in CONDITIONS
    ]
    return mpc + learned


def identity(line: dict[str, Any]) -> str:
    """What an episode is within one folder: a task's or a line's fields, the controller by name only."""
    name = split_name(line["controller"])[0]
    fields = [name, line["scenario"], line["seed"], line["settings"], line["overrides"], line["max_steps"]]
    return json.dumps([*fields, line["wrapper"]], sort_keys=True, default=list)


def folder_lines(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """Every line of the results files in ``folder``, by condition (the file name's stem before the first dot)."""
    found: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for path in sorted([*folder.glob("*.jsonl"), *folder.glob("*.jsonl.gz")]):
        found[path.name.split(".")[0]] += read_lines(path)
    return found


def run_sweeps(
    chosen: list[Sweep], folder: Path, max_steps: int | None, workers: int | None, show_progress: bool | None
) -> None:
    """Run the episodes of ``chosen`` that the files in ``folder`` lack, each sweep into its file."""
    have = {identity(line) for lines in folder_lines(folder).values() for line in lines}
    for sweep in chosen:
        _run_missing(sweep.tasks(max_steps), sweep.file(folder), have, workers, show_progress)


def _run_missing(
    tasks: list[EpisodeTask], path: Path, have: set[str], workers: int | None, show_progress: bool | None
) -> None:
    """Append to ``path`` the episodes of ``tasks`` whose :func:`identity` is not in ``have``."""
    todo = [task for task in tasks if identity(vars(task)) not in have]
    if todo:
        lines = run_sweep(todo, workers=workers, results=path, show_progress=show_progress)
        have.update(identity(line) for line in lines)


def mappo_sweeps(model: str | Path) -> list[tuple[Sweep, str, str]]:
    """The BenchMARL reference's evaluations: (sweep, stem of its lines file, stem of its JSON report)."""
    name = (f"benchmarl:{model}",)
    # sampled: the policy as trained (motions drawn, seeded per episode); the thesis start is fixed, so only that varies
    sampled = Sweep("thesis", name, settings={"deterministic": False}, seeds=tuple(range(30)))
    return [
        (Sweep("thesis", name), "episodes", "thesis"),
        (Sweep("thesis_mult", name), "episodes_mult", "thesis_mult"),
        (Sweep("heldout", name), "episodes_heldout", "heldout"),
        (sampled, "episodes_sampled", "thesis_sampled"),
    ]


def evaluate_mappo(
    model: str | Path, out: Path, max_steps: int | None = None, workers: int | None = None, quiet: bool = False
) -> list[Path]:
    """The BenchMARL policy ``benchmarl:model`` on the comparison's conditions: lines and a swarm-eval/1 JSON each.

    Writes ``out/<lines>.jsonl.gz`` (resumable, as every sweep here) and ``out/<report>.json``
    for each of :func:`mappo_sweeps`; returns the JSON paths.
    """
    paths = []
    for sweep, lines_name, report_name in mappo_sweeps(model):
        tasks, path = sweep.tasks(max_steps), out / f"{lines_name}.jsonl.gz"
        _run_missing(tasks, path, {identity(line) for line in read_lines(path)}, workers, False if quiet else None)
        found = {identity(line): line for line in read_lines(path)}
        condition = CONDITIONS[sweep.condition]
        scenario = load_scenario(tasks[0].scenario)
        scenario = scenario.with_overrides(**condition.overrides) if condition.overrides else scenario
        controller = build(sweep.controllers[0], scenario, sweep.settings, None)
        records = [found[identity(vars(task))] for task in tasks]
        result = build_result(
            controller.name, condition.scenario, describe_disturbance(scenario), controller.settings_dict, records
        )
        paths.append(out / f"{report_name}.json")
        paths[-1].write_text(json.dumps(result, indent=2) + "\n")
    return paths


def _texts() -> dict[str, str]:
    return {key: condition.text for key, condition in CONDITIONS.items()}


def summary(lines: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and medians of one cell."""
    n = len(lines)
    robots = len(lines[0]["final_distance"])
    steps = np.concatenate([line["step_solve_ms"] for line in lines])
    parked = [line["parked_step"] for line in lines if line["parked_step"] is not None]
    overridden = [line.get("overridden_robot_steps") for line in lines]
    return {
        "n": n,
        "success": sum(line["success"] for line in lines),
        "collided": sum(line["collisions"] > 0 for line in lines),
        "parked_step": float(np.median(parked)) if parked else None,
        "override_rate": None
        if None in overridden
        else sum(overridden) / sum(line["steps"] * robots for line in lines),
        "ms_median": float(np.median(steps)),
        "ms_p95": float(np.percentile(steps, 95)),
    }


def table(found: dict[tuple[str, str], list[dict[str, Any]]]) -> str:
    """The markdown table: one row per controller, one block of columns per condition."""
    head = "| condition | controller | success | episodes with a collision | shield overrides (robot-steps) "
    head += "| median parked step | ms / step (median, p95) |"
    rows = [head, "|---|---|---|---|---|---|---|"]
    for condition, text in _texts().items():
        for name in ORDER:
            if (condition, name) in NOT_APPLICABLE:
                rows.append(f"| {text} | {name} | {NOT_APPLICABLE[condition, name]} | | | | |")
                continue
            lines = found.get((condition, name))
            if not lines:
                continue
            s = summary(lines)
            override = "—" if s["override_rate"] is None else f"{100 * s['override_rate']:.2f} %"
            parked = "—" if s["parked_step"] is None else f"{s['parked_step']:.0f}"
            rows.append(
                f"| {text} | {name} | {format_rate(s['success'], s['n'])} | {format_rate(s['collided'], s['n'])} "
                f"| {override} | {parked} | {s['ms_median']:.2f}, {s['ms_p95']:.2f} |"
            )
    return "\n".join(rows)


def _percent(k: int, n: int) -> str:
    """``"96 [90, 98]"``: a rate and its Wilson interval, in percent."""
    lo, hi = (100 * v for v in wilson_interval(k, n))
    return f"{100 * k / n:.0f} [{lo:.0f}, {hi:.0f}]"


def compact_table(found: dict[tuple[str, str], list[dict[str, Any]]]) -> str:
    """The README's table: one row per controller, per condition ``success / collision % [Wilson], n, overrides``."""
    rows = ["| controller | " + " | ".join(_texts().values()) + " |", "|---|" + "---|" * len(CONDITIONS)]
    for name in ORDER:
        cells_ = []
        for condition in CONDITIONS:
            lines = found.get((condition, name))
            if (condition, name) in NOT_APPLICABLE:
                cells_.append(NOT_APPLICABLE[condition, name])
            elif not lines:
                cells_.append("not run")
            else:
                s = summary(lines)
                text = f"{_percent(s['success'], s['n'])} / {_percent(s['collided'], s['n'])}, n = {s['n']}"
                if s["override_rate"] is not None:
                    text += f", overrides {100 * s['override_rate']:.2f} %"
                cells_.append(text)
        rows.append(f"| {name} | " + " | ".join(cells_) + " |")
    return "\n".join(rows)


def differences(found: dict[tuple[str, str], list[dict[str, Any]]], pairs: list[tuple[str, str]]) -> str:
    """For each condition and pair of controllers: whether success and collision rates differ (``rates_differ``)."""
    out = []
    for condition, text in _texts().items():
        for a, b in pairs:
            if (condition, a) not in found or (condition, b) not in found:
                continue
            sa, sb = summary(found[condition, a]), summary(found[condition, b])
            verdict = []
            for key in ("success", "collided"):
                differ = rates_differ(sa[key], sa["n"], sb[key], sb["n"])
                word = "differ" if differ else "do not differ"
                verdict.append(f"{key} {sa[key]}/{sa['n']} vs {sb[key]}/{sb['n']}: {word}")
            out.append(f"- {text}: {a} vs {b}: " + "; ".join(verdict))
    return "\n".join(out)


PAIRS = [
    ("ppo", "ppo + shield"),
    ("maskable-ppo", "maskable-ppo + shield"),
    ("ppo", "maskable-ppo"),
    ("ppo + shield", "nominal"),
    ("maskable-ppo", "nominal"),
    ("maskable-ppo", "robust"),
    ("maskable-ppo", "stochastic"),
    ("ppo + shield", "stochastic"),
    ("ppo", "greedy"),
    ("maskable-ppo", "tube"),
]


def parse_choices(parser: argparse.ArgumentParser, flag: str, text: str, known: list[str]) -> list[str]:
    """The comma list ``text`` of option ``flag``, each one of ``known`` (else the parser's one-line error)."""
    chosen = [c for c in text.split(",") if c]
    unknown = [c for c in chosen if c not in known]
    if unknown:
        parser.error(f"{flag}: unknown {unknown}; expected some of {known}")
    return chosen


def parse_conditions(parser: argparse.ArgumentParser, text: str) -> list[str]:
    """The ``--conditions`` comma list, each a key of :data:`CONDITIONS` (else the parser's one-line error)."""
    return parse_choices(parser, "--conditions", text, list(CONDITIONS))


def main(argv: list[str] | None = None) -> int:
    """Run the sweeps the folder lacks (unless ``--report-only``), then print and write ``COMPARISON.md``."""
    parser = argparse.ArgumentParser(prog="swarm-rl-comparison", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of COMPARISON.md (default: %(default)s)")
    parser.add_argument("--ppo", default=PPO_MODEL, help="the PPO model.zip (default: %(default)s)")
    parser.add_argument("--maskable", default=MASKABLE_MODEL, help="the MaskablePPO model.zip (default: %(default)s)")
    parser.add_argument("--conditions", default=",".join(CONDITIONS), help="comma list (default: %(default)s)")
    parser.add_argument(
        "--controllers", help="comma list of controller names to run, e.g. nominal,ppo (default: every one)"
    )
    parser.add_argument("--max-steps", type=int, help="cap on the episode length (default: the scenario's)")
    parser.add_argument("--workers", type=int, help="processes of each sweep (default: every core)")
    parser.add_argument("--report-only", action="store_true", help="only write the report from the lines there")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    conditions = parse_conditions(parser, args.conditions)
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps: expected an integer >= 1, got {args.max_steps}")
    folder = args.out / "comparison"
    if not args.report_only:
        wanted = None if args.controllers is None else {c for c in args.controllers.split(",") if c}
        chosen = [
            Sweep(s.condition, names, s.wrapper, s.tag, s.settings)
            for s in sweeps(args.ppo, args.maskable)
            if s.condition in conditions
            and (names := tuple(c for c in s.controllers if wanted is None or split_name(c)[0] in wanted))
        ]
        try:
            run_sweeps(chosen, folder, args.max_steps, args.workers, False if args.quiet else None)
        except ValueError as err:
            print(f"swarm-rl-comparison: error: {err}", file=sys.stderr)
            return 2
    text = report(cells(folder))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "COMPARISON.md").write_text(text)
    print(text)
    return 0


def cells(folder: Path) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Episode lines per (condition, controller label); of lines of the same episode the last counts."""
    found: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for condition, lines in folder_lines(folder).items():
        for line in {identity(line): line for line in lines}.values():
            found[condition, label(line)].append(line)
    return found


def report(found: dict[tuple[str, str], list[dict[str, Any]]]) -> str:
    """``COMPARISON.md``: the full table, the compact one and the pairwise tests."""
    text = table(found) + "\n\nCompact (success / episodes with a collision, % [Wilson 95 %]):\n\n"
    text += (
        compact_table(found)
        + "\n\nRates compared with `rates_differ` (Wilson overlap or two-proportion test, 5 %):\n\n"
    )
    return text + differences(found, PAIRS) + "\n"


def label(line: dict[str, Any]) -> str:
    """``ppo``, ``maskable-ppo + shield``, ...: the controller's name without its argument, and its wrapper."""
    name = split_name(line["controller"])[0]
    return f"{name} + {line['wrapper']}" if line.get("wrapper") else name


if __name__ == "__main__":
    raise SystemExit(main())
