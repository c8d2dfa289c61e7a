"""Why a learned policy's episode fails: the robots left unparked, what holds them, and what the expert would do.

A policy's deterministic episodes are rerun from their committed ``swarm-eval-episode/1`` lines
(:func:`swarm_env.evaluation.runner.run_episode`, the same controller name, scenario, seed and
step cap; an episode counts as reproduced when its success, steps and final distances equal the
line's). For every robot unparked at the end:

- **frozen** or **moving**: frozen when no pose of the last ``window`` steps lies farther than
  ``still`` from the final position (spinning in place, motion 0, the safe motion), moving
  otherwise (:func:`window_displacement`);
- **what lies on or near its straight path to the goal** (:func:`path_blocker`): the first,
  along the segment, of a parked robot, an unparked robot or an obstacle whose centre comes
  within ``2 R_rob + margin`` (robots) or ``R_obs + R_rob + margin`` (obstacles) of it; else
  nothing. ``margin`` defaults to :data:`MARGIN`, about the radius of the arc motion, the room
  the robot needs to turn;
- whether the **arc** (motion 1) is masked at its final pose (:class:`swarm_env.masks.ActionMasker`);
- the **expert's labels** on the last ``window`` states (a fresh expert stepped through them in
  order, as DAgger labels) beside the policy's masked argmax and its probability of the arc;
- whether the **expert started from the stalled team** (every robot's final pose as its start,
  same goals and obstacles) parks every robot within ``--recovery-steps``: is the state
  recoverable.

``python -m train.stalls --lines FILE --controller NAME --out OUT.jsonl`` writes one line per
failed episode; :mod:`train.stalls_report` turns the lines into tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.registry import make_controller
from swarm_env.evaluation.runner import run_episode
from swarm_env.evaluation.sweep import read_lines
from swarm_env.masks import ActionMasker
from swarm_env.scenario import SAFE_MOTION, Scenario, load_scenario
from swarm_env.validation import check_int, check_number

#: Steps over which a robot must not move to count as frozen: about 18 turns of spinning in place.
WINDOW = 300
#: Largest displacement (m) over the window of a frozen robot: spinning moves it by 0 without disturbance.
STILL = 1e-3
#: Extra clearance (m) around the straight path within which a robot or obstacle holds it: about
#: the arc motion's turning radius (``|v / omega|`` = 0.30 m for the seed's robot).
MARGIN = 0.3
#: The motion that moves the robot (the seed's two motions: 0 spins, 1 arcs).
ARC = 1 - SAFE_MOTION
#: What can lie on the path, in the order of the tables.
BLOCKERS = ("parked robot", "unparked robot", "obstacle", "nothing")


def window_displacement(trajectory: np.ndarray, window: int) -> np.ndarray:
    """``(N,)``: the farthest any of the last ``window + 1`` positions lies from the final one (m).

    Args:
        trajectory: ``(T + 1, N, 3)`` poses.
        window: steps looked back (the whole episode when it is shorter).
    """
    check_int("window", window, 1)
    recent = trajectory[-(window + 1) :, :, :2]  # (window + 1, N, 2)
    return np.linalg.norm(recent - recent[-1], axis=2).max(axis=0)


def path_blocker(
    robot: int,
    positions: np.ndarray,
    goals: np.ndarray,
    parked: np.ndarray,
    scenario: Scenario,
    margin: float = MARGIN,
) -> tuple[str, int | None, float | None]:
    """What first lies on or near ``robot``'s straight segment to its goal.

    Args:
        robot: the robot's index.
        positions: ``(N, 2)`` positions of the team.
        goals: ``(N, 2)`` goals.
        parked: ``(N,)`` which robots are parked.
        scenario: radii and obstacles.
        margin: clearance (m) added to the contact distance.

    Returns:
        ``(kind, index, along)``: one of :data:`BLOCKERS`, the other robot's or obstacle's index
        (``None`` for nothing) and how far along the segment its closest point lies (m).
    """
    check_number("margin", margin)
    start, goal = positions[robot], goals[robot]
    segment = goal - start
    length = float(np.hypot(*segment))
    r_rob = scenario.robot.radius
    centres = [np.delete(positions, robot, axis=0), scenario.obstacle_centers.reshape(-1, 2)]
    reach = [np.full(len(positions) - 1, 2 * r_rob + margin), scenario.obstacle_radii + r_rob + margin]
    others = np.delete(np.arange(len(positions)), robot)
    kinds = [np.where(parked[others], "parked robot", "unparked robot"), np.full(scenario.n_obstacles, "obstacle")]
    indices = [others, np.arange(scenario.n_obstacles)]
    centre, within, kind, index = (np.concatenate(x) for x in (centres, reach, kinds, indices))
    if not len(centre):
        return "nothing", None, None
    t = np.clip((centre - start) @ segment / max(length**2, 1e-12), 0.0, 1.0)  # (K,) the closest point's parameter
    distance = np.linalg.norm(start + t[:, None] * segment - centre, axis=1)
    hits = np.flatnonzero(distance < within)
    if not hits.size:
        return "nothing", None, None
    first = hits[np.argmin(t[hits])]
    return str(kind[first]), int(index[first]), round(float(t[first] * length), 4)


def unparked_robots(
    trajectory: np.ndarray, scenario: Scenario, window: int = WINDOW, still: float = STILL, margin: float = MARGIN
) -> list[dict[str, Any]]:
    """One entry per robot unparked at the end of ``trajectory``: its distance, motion state, path and arc mask.

    Args:
        trajectory: ``(T + 1, N, 3)`` poses of an episode on ``scenario``.
        scenario: the episode's scenario.
        window: steps of the frozen test (:func:`window_displacement`).
        still: largest displacement of a frozen robot (m).
        margin: :func:`path_blocker`'s clearance.
    """
    check_number("still", still, positive=True)
    final = trajectory[-1]
    distance = np.linalg.norm(final[:, :2] - scenario.goals, axis=1)
    parked = distance <= scenario.goal_tolerance
    moved = window_displacement(trajectory, window)
    masks = ActionMasker(scenario)(final[None])[0].astype(bool)  # (N, M)
    out = []
    for i in np.flatnonzero(~parked):
        kind, index, along = path_blocker(int(i), final[:, :2], scenario.goals, parked, scenario, margin)
        out.append(
            {
                "robot": int(i),
                "distance": round(float(distance[i]), 4),
                "state": "frozen" if moved[i] <= still else "moving",
                "displacement": round(float(moved[i]), 4),
                "blocker": kind,
                "blocker_index": index,
                "blocker_along": along,
                "arc_masked": not bool(masks[i, ARC]),
            }
        )
    return out


def stalled_scenario(scenario: Scenario, poses: np.ndarray) -> Scenario:
    """``scenario`` with every robot starting at ``poses`` ``(N, 3)``: same goals, obstacles, step cap."""
    return dataclasses.replace(scenario, starts=np.array(poses, dtype=np.float64), name=f"{scenario.name}@stalled")


def expert_labels(expert: str, scenario: Scenario, states: np.ndarray, robots: Sequence[int]) -> np.ndarray:
    """``(S, R)``: a fresh ``expert``'s motion for each of ``robots`` at each of ``states`` ``(S, N, 3)``, in order."""
    controller = make_controller(expert, scenario)
    controller.reset()
    controller.seed(0)
    rows = []
    for poses in states:
        plan = controller.act(poses)
        rows.append([plan[controller.agents[i]] for i in robots])
    return np.asarray(rows, dtype=np.int64).reshape(len(states), len(robots))


def compare_labels(
    policy: Any, expert: str, scenario: Scenario, states: np.ndarray, robots: Sequence[int]
) -> list[dict[str, Any]]:
    """Per robot, over ``states``: how often the arc is allowed, the expert's arc, the policy's arc and P(arc).

    Args:
        policy: a :class:`train.policy.MaskablePPOController` (``action_masks``, ``probabilities``).
        expert: a registered controller name.
        scenario: the episode's scenario.
        states: ``(S, N, 3)`` team poses in the order visited.
        robots: the robots to report.
    """
    labels = expert_labels(expert, scenario, states, robots)  # (S, R)
    masks = np.stack([policy.action_masks(p)[list(robots)] for p in states])  # (S, R, M)
    probs = np.stack([policy.probabilities(p)[list(robots)] for p in states])  # (S, R, M)
    argmax = probs.argmax(axis=2)
    allowed = masks[:, :, ARC]
    out = []
    for k, i in enumerate(robots):
        ok = allowed[:, k]
        taught = (labels[:, k] == ARC) & ok  # where the expert would arc: the policy's P(arc) there
        out.append(
            {
                "robot": int(i),
                "states": len(states),
                "arc_allowed": int(ok.sum()),
                "expert_arc": int((labels[:, k] == ARC).sum()),
                "expert_arc_allowed": int(taught.sum()),
                "policy_arc": int((argmax[:, k] == ARC).sum()),
                "policy_p_arc_allowed": None if not ok.any() else round(float(probs[ok, k, ARC].mean()), 4),
                "policy_p_arc_max": None if not ok.any() else round(float(probs[ok, k, ARC].max()), 4),
                "policy_p_arc_at_expert_arc": (
                    None if not taught.any() else round(float(probs[taught, k, ARC].mean()), 4)
                ),
                "final_expert": int(labels[-1, k]),
                "final_p_arc": round(float(probs[-1, k, ARC]), 4),
            }
        )
    return out


def recovery(expert: str, scenario: Scenario, poses: np.ndarray, robots: Sequence[int], steps: int) -> dict[str, Any]:
    """Whether ``expert`` started from the team's ``poses`` parks every robot (and ``robots``) within ``steps``."""
    stalled = stalled_scenario(scenario, poses)
    episode = run_episode(make_controller(expert, stalled), stalled, 0, max_steps=steps)
    distance = np.asarray(episode.record["final_distance"])
    return {
        "expert": expert,
        "success": bool(episode.record["success"]),
        "steps": int(episode.record["steps"]),
        "collisions": int(episode.record["collisions"]),
        "stalled_parked": int((distance[list(robots)] <= scenario.goal_tolerance).sum()),
    }


def reproduced(record: dict[str, Any], line: dict[str, Any]) -> bool:
    """Whether a rerun's record has the committed line's success, steps and final distances."""
    return all(record[k] == line[k] for k in ("success", "steps", "final_distance"))


def analyse(
    line: dict[str, Any], experts: Sequence[str], window: int, recovery_steps: int, margin: float = MARGIN
) -> dict[str, Any]:
    """The stall record of one committed episode line: rerun, unparked robots, labels and recovery per expert."""
    scenario = load_scenario(line["scenario"])
    policy = make_controller(line["controller"], scenario, **line.get("settings", {}))
    begin = time.perf_counter()
    episode = run_episode(policy, scenario, int(line["seed"]), max_steps=line.get("max_steps"))
    trajectory = episode.trajectory
    robots = unparked_robots(trajectory, scenario, window, margin=margin)
    indices = [r["robot"] for r in robots]
    out: dict[str, Any] = {
        "controller": line["controller"],
        "scenario": line["scenario"],
        "seed": int(line["seed"]),
        "reproduced": reproduced(episode.record, line),
        "success": bool(episode.record["success"]),
        "steps": int(episode.record["steps"]),
        "n_robots": scenario.n_robots,
        "unparked": robots,
        "final_poses": np.round(trajectory[-1], 6).tolist(),
        "labels": {},
        "recovery": {},
    }
    for expert in experts:
        if indices:
            states = trajectory[-min(window, len(trajectory)) :]
            out["labels"][expert] = compare_labels(policy, expert, scenario, states, indices)
            out["recovery"][expert] = recovery(expert, scenario, trajectory[-1], indices, recovery_steps)
    out["wall_s"] = round(time.perf_counter() - begin, 1)
    return out


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m train.stalls``: the stall records of a controller's failed episodes in a results file."""
    parser = argparse.ArgumentParser(prog="python -m train.stalls", description=__doc__.split("\n")[0])
    parser.add_argument("--lines", required=True, help="swarm-eval-episode/1 lines (.jsonl or .jsonl.gz)")
    parser.add_argument("--controller", required=True, help="the controller name of the lines to rerun")
    parser.add_argument("--experts", default="distributed", help="comma list of registered expert controllers")
    parser.add_argument("--window", type=int, default=WINDOW, help="steps of the frozen test and of the labels")
    parser.add_argument("--recovery-steps", type=int, default=1500, help="step cap of the expert from the stall")
    parser.add_argument("--margin", type=float, default=MARGIN, help="clearance (m) around the straight path")
    parser.add_argument("--all", action="store_true", help="rerun the successful episodes too")
    parser.add_argument("--out", required=True, help="output .jsonl (episodes it holds are skipped)")
    args = parser.parse_args(argv)
    check_int("window", args.window, 1)
    check_int("recovery_steps", args.recovery_steps, 1)
    lines = [ln for ln in read_lines(Path(args.lines)) if ln["controller"] == args.controller]
    if not lines:
        raise ValueError(f"controller: no line of {args.lines!r} is for {args.controller!r}")
    out = Path(args.out)
    done = set()
    if out.exists():
        done = {(r["scenario"], r["seed"]) for r in map(json.loads, out.read_text().splitlines())}
    experts = [e for e in args.experts.split(",") if e]
    for line in lines:
        if (line["scenario"], line["seed"]) in done or (line["success"] and not args.all):
            continue
        record = analyse(line, experts, args.window, args.recovery_steps, args.margin)
        with out.open("a") as fh:
            fh.write(json.dumps(record) + "\n")
        kinds = [f"{r['robot']}:{r['state']}/{r['blocker']}" for r in record["unparked"]]
        print(f"{line['scenario']}: reproduced {record['reproduced']}, {kinds}, {record['wall_s']} s", flush=True)


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """The stall records of ``path`` (``.jsonl`` or ``.jsonl.gz``)."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        return [json.loads(row) for row in fh if row.strip()]


if __name__ == "__main__":
    main()
