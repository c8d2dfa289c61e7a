"""The expert under the env's action masks, as DAgger executes it: does it park, from the start or from a stall?

The learner only ever picks motions the masks allow (:mod:`swarm_env.masks`: safe whatever the
neighbours do), while the expert plans the whole team and is evaluated without them. Where the
expert's motion is forbidden, :func:`train.dagger.collect` executes spinning instead and drops
the label. So the question that decides whether imitation can park a stalled team is whether
*that* closed loop parks: :func:`masked_episode`.

``python -m train.stalls_masked --records R.jsonl [...] --out OUT.jsonl`` runs it from the final
poses of each stall record (:mod:`train.stalls`); ``--scenario NAME`` (a range ``seed=A..B``
allowed) from the layouts' own starts.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.registry import make_controller
from swarm_env.scenario import SAFE_MOTION, Scenario, load_scenario
from swarm_env.scenario.names import expand_scenarios
from swarm_env.validation import check_int
from train.stalls import read_records, stalled_scenario


def masked_episode(expert: str, scenario: Scenario, max_steps: int) -> dict[str, Any]:
    """One closed loop of ``expert`` whose forbidden motions are replaced by spinning (DAgger's execution).

    Args:
        expert: a registered controller name.
        scenario: the task (its starts are the episode's first poses).
        max_steps: episode cap.

    Returns:
        ``success`` (every robot parked, no collision), ``steps``, ``parked`` (robots parked at
        the end, a list of booleans), ``collided``, ``replaced`` (robot-steps whose motion a
        mask forbade) and ``yielded`` (robots parked at the start that leave their goal at some
        step: the expert moving a parked robot out of another's way).
    """
    from swarm_env.batched import BatchedParking

    check_int("max_steps", max_steps, 1)
    sim = BatchedParking(scenario, 1, autoreset=False, action_mask=True, max_steps=max_steps)
    _, infos = sim.reset(seed=0)
    controller = make_controller(expert, sim.scenario)
    controller.reset()
    controller.seed(0)
    n = sim.n_robots
    replaced = steps = 0
    collided = False
    parked = np.asarray(infos["parked"][0], dtype=bool)
    left = np.zeros(n, dtype=bool)
    first = parked.copy()
    while not parked.all():
        masks = infos["action_mask"][0].astype(bool)
        plan = controller.act(sim.poses[0])
        labels = np.array([plan[a] for a in controller.agents], dtype=np.int64)
        allowed = masks[np.arange(n), labels]
        replaced += int((~allowed).sum())
        _, _, terminated, truncated, infos = sim.step(np.where(allowed, labels, SAFE_MOTION)[None])
        steps += 1
        collided |= bool(infos["collided"][0].any())
        parked = np.asarray(infos["parked"][0], dtype=bool)
        left |= first & ~parked
        if terminated[0] or truncated[0]:
            break
    return {
        "expert": expert,
        "success": bool(parked.all() and not collided),
        "steps": steps,
        "parked": parked.tolist(),
        "collided": collided,
        "replaced": replaced,
        "yielded": int(left.sum()),
    }


def from_record(record: dict[str, Any], expert: str, max_steps: int) -> dict[str, Any]:
    """:func:`masked_episode` from a stall record's final poses; its stalled robots parked counted."""
    scenario = load_scenario(record["scenario"])
    result = masked_episode(expert, stalled_scenario(scenario, np.asarray(record["final_poses"])), max_steps)
    stalled = [r["robot"] for r in record["unparked"]]
    return {
        "controller": record["controller"],
        "scenario": record["scenario"],
        "start": "stall",
        **result,
        "stalled": len(stalled),
        "stalled_parked": int(sum(result["parked"][i] for i in stalled)),
    }


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m train.stalls_masked``: one line per record or layout in ``--out`` (those it holds skipped)."""
    parser = argparse.ArgumentParser(prog="python -m train.stalls_masked", description=__doc__.split("\n")[0])
    parser.add_argument("--records", nargs="*", default=[], help="stall records of train.stalls")
    parser.add_argument("--scenario", help="layouts to start from (a range seed=A..B allowed)")
    parser.add_argument("--expert", default="distributed")
    parser.add_argument("--max-steps", type=int, default=1500)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    out = Path(args.out)
    done = set()
    if out.exists():
        done = {(r.get("controller"), r["scenario"]) for r in map(json.loads, out.read_text().splitlines())}
    jobs: list[tuple[str | None, str, Any]] = []
    for path in args.records:
        jobs += [(rec["controller"], rec["scenario"], rec) for rec in read_records(path)]
    if args.scenario:
        jobs += [(None, name, None) for name in expand_scenarios(args.scenario)]
    for controller, name, record in jobs:
        if (controller, name) in done:
            continue
        if record is not None:
            line = from_record(record, args.expert, args.max_steps)
        else:
            line = {"controller": None, "scenario": name, "start": "layout"}
            line.update(masked_episode(args.expert, load_scenario(name), args.max_steps))
        with out.open("a") as fh:
            fh.write(json.dumps(line) + "\n")
        print(f"{name}: success {line['success']}, {line['steps']} steps, yielded {line['yielded']}", flush=True)


if __name__ == "__main__":
    main()
