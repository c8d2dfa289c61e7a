"""The table of ``results/obs_ablation/ablation.md``, from episode lines and training records alone.

Each ablated run (a folder here with ``seed0/settings.json``) is compared with the team-size
curriculum run of ``results/teams`` (``n_neighbors = 3``, the env's default observation) and
with ``distributed`` on the same layouts: the teams of 12 and 24 of ``results/teams`` and the
100 held-out layouts of 3 robots. Per run and team size: success and collisions with Wilson
95 % intervals and the episode count, whether success differs
(:func:`swarm_env.evaluation.stats.rates_differ`) from the reference run's and from
``distributed``'s, the two-proportion p-value against the reference, the robots parked at the
end; and per run its training settings that differ from the reference's, wall time and
robot-steps. Run from the repository root::

    python results/obs_ablation/report.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from swarm_env.evaluation.report import summarize  # noqa: E402
from swarm_env.evaluation.stats import format_rate, rates_differ, two_proportion_p_value  # noqa: E402
from swarm_env.evaluation.sweep import read_lines  # noqa: E402
from swarm_env.scenario import load_scenario  # noqa: E402

HERE = Path(__file__).resolve().parent
TEAMS = ROOT / "results" / "teams"
REFERENCE = "maskable-ppo:results/teams/curriculum/seed0/model.zip"
#: Each training seed's run with the env's default observation: what a run of that seed is compared with.
REFERENCES = {"seed0": REFERENCE, "seed1": "maskable-ppo:results/obs_ablation/neighbors3/seed1/model.zip"}
PEER = "distributed"
SIZES = (3, 12, 24)
#: Training settings that say what a run is (the rest is the reference command's).
SHOWN = ("n_neighbors", "n_obstacles_observed", "n_envs", "train_max_steps", "timesteps", "seed")


def lines() -> list[dict[str, Any]]:
    """The episode lines here and those of the reference run and distributed in ``results/teams``."""
    found = [line for path in sorted(HERE.glob("*.jsonl.gz")) for line in read_lines(path)]
    for name in ("curriculum", "distributed"):
        for n in (12, 24):
            found += read_lines(TEAMS / f"{name}_N{n}.jsonl.gz")
    return found


def by_cell(found: list[dict[str, Any]]) -> dict[tuple[str, int], list[dict[str, Any]]]:
    """Lines by (controller, N), each list ordered by layout; a repeated episode key counts once."""
    cells: dict[tuple[str, int], dict[str, dict[str, Any]]] = {}
    for line in found:
        cells.setdefault((line["controller"], load_scenario(line["scenario"]).n_robots), {})[line["key"]] = line
    return {key: sorted(value.values(), key=lambda r: r["scenario"]) for key, value in cells.items()}


def label(controller: str) -> str:
    """``maskable-ppo:results/obs_ablation/neighbors6/seed0/model.zip`` -> ``neighbors6/seed0``."""
    if controller.startswith("maskable-ppo:"):
        run = Path(controller.partition(":")[2]).parent
        return f"{run.parent.name}/{run.name}" + (" (reference)" if controller in REFERENCES.values() else "")
    return controller


def seed_of(controller: str) -> str:
    """The training seed's folder name of a model (``seed0``), or ``""`` for a registered controller."""
    return Path(controller.partition(":")[2]).parent.name if controller.startswith("maskable-ppo:") else ""


def verdict(records: list[dict[str, Any]], other: list[dict[str, Any]]) -> tuple[str, float | None]:
    """``yes`` / ``no`` (rates_differ) and the two-proportion p-value; ``—`` where the layouts differ."""
    if not other or [r["scenario"] for r in records] != [r["scenario"] for r in other]:
        return "—", None
    k, n = sum(r["success"] for r in records), len(records)
    ko, no = sum(r["success"] for r in other), len(other)
    return ("yes" if rates_differ(k, n, ko, no) else "no"), two_proportion_p_value(k, n, ko, no)


def table(cells: dict[tuple[str, int], list[dict[str, Any]]]) -> str:
    """The per-run, per-size table."""
    out = [
        "| run | N | layouts | success [95 % CI] | differs from reference (p) | differs from distributed | "
        "collisions [95 % CI] | robots parked |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in SIZES:
        names = sorted(
            {c for c, size in cells if size == n},
            key=lambda c: (c == PEER, seed_of(c), c not in REFERENCES.values(), c),
        )
        for name in names:
            records = cells[(name, n)]
            reference = REFERENCES.get(seed_of(name), "")
            s = summarize(records)
            tolerance = load_scenario(records[0]["scenario"]).goal_tolerance
            parked = np.mean([np.mean(np.asarray(r["final_distance"]) <= tolerance) for r in records])
            ref, p = ("—", None) if name in (reference, PEER) else verdict(records, cells.get((reference, n), []))
            peer = "—" if name == PEER else verdict(records, cells.get((PEER, n), []))[0]
            ref_text = ref if p is None else f"{ref} ({p:.2f})"
            out.append(
                f"| {label(name)} | {n} | {s['episodes']} | {format_rate(s['success_count'], s['episodes'])} | "
                f"{ref_text} | {peer} | {format_rate(s['collision_count'], s['episodes'])} | {100 * parked:.0f} % |"
            )
    return "\n".join(out) + "\n"


def pooled(cells: dict[tuple[str, int], list[dict[str, Any]]]) -> str:
    """Each default-observation run against the same seed's six-neighbour run, the seeds' episodes pooled."""
    six = "maskable-ppo:results/obs_ablation/neighbors6/{}/model.zip"
    pairs = [(ref, six.format(seed)) for seed, ref in REFERENCES.items()]
    out = [
        "| N | 3 neighbours, seeds 0 + 1 | 6 neighbours, seeds 0 + 1 | differs (p) |",
        "|---|---|---|---|",
    ]
    for n in SIZES:
        if not all((c, n) in cells for pair in pairs for c in pair):
            continue
        three = [r for a, _ in pairs for r in cells[(a, n)]]
        six = [r for _, b in pairs for r in cells[(b, n)]]
        k3, k6 = sum(r["success"] for r in three), sum(r["success"] for r in six)
        differs = "yes" if rates_differ(k3, len(three), k6, len(six)) else "no"
        p = two_proportion_p_value(k3, len(three), k6, len(six))
        out.append(f"| {n} | {format_rate(k3, len(three))} | {format_rate(k6, len(six))} | {differs} ({p:.2f}) |")
    return "\n".join(out) + "\n"


def runs() -> str:
    """Per training run: what it changed, wall time, robot-steps, expert calls, the longest labelled episode."""
    out = [
        "| run | " + " | ".join(SHOWN) + " | wall (min) | robot-steps | expert calls | "
        "longest labelled episode (team steps) |",
        "|---|" + "---|" * (len(SHOWN) + 4),
    ]
    found = sorted(p.parent for p in HERE.glob("*/seed*/settings.json"))
    paths = [TEAMS / "curriculum" / "seed0"] + sorted(found, key=lambda p: (p.name, p.parent.name))
    for path in paths:
        record = json.loads((path / "settings.json").read_text())
        settings = record["settings"]
        task = record.get("task", {})
        # Records without the task flags hold the task's settings under "task" only.
        shown = [settings.get(k, task.get(k)) for k in SHOWN[:-1]] + [settings["seed"]]
        # The n_envs episode slots step in lockstep, one expert call each per loop pass, and a round
        # starts every slot afresh: no episode of a round gets past calls / n_envs team steps.
        # An episode also ends at --train-max-steps (unset: the scenario's, 1,500 for thesis and the generator).
        cap = settings["train_max_steps"] or load_scenario("thesis").max_steps
        per_slot = min(max(r["expert_calls"] // settings["n_envs"] for r in record["rounds"]), cap)
        name = f"{path.parent.name}/{path.name}" + (" (reference)" if path.parent.name == "curriculum" else "")
        out.append(
            f"| {name} | " + " | ".join(map(str, shown)) + f" | {record['wall_time_s'] / 60:.1f} | "
            f"{record['timesteps_done']:,} | {record['expert_calls']:,} | {per_slot} |"
        )
    return "\n".join(out) + "\n"


def main() -> int:
    """Write ``ablation.md`` here and print it."""
    cells = by_cell(lines())
    text = (
        "# Observation and episode-length ablation of the team-curriculum DAgger run\n\n"
        "Written by `python results/obs_ablation/report.py` from the episode lines here and in "
        "`results/teams`. One training seed per run. N = 12, 24: "
        "`random:N=<N>,obstacles=<N/6>,seed=2000000000..2000000019`, capped at 1,500 steps; N = 3: "
        "`random:N=3,obstacles=2,seed=1000000000..1000000099`, the evaluator's default cap. *Differs*: "
        "non-overlapping Wilson intervals or a two-proportion test below 0.05 on the same layouts; "
        "the reference is the team-size curriculum run of `results/teams` (3 neighbours, 3 obstacles).\n\n"
        + table(cells)
        + "\nThe observation's neighbour count over both training seeds (episodes pooled; the same layouts "
        "twice, so a guide, not an independent test)\n\n" + pooled(cells) + "\nTraining runs\n\n" + runs()
    )
    (HERE / "ablation.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
