"""What the robots left unparked do in the held-out layouts a masked MAPPO run fails: ``stalls.md``.

Each run's first ``K`` failed held-out episodes (from ``seedS/episodes_heldout.jsonl.gz``) are
replayed in the ParallelEnv with the run's policy (``benchmarl:seedS/policy.pt``, its masks on),
checked against the line's final distances; for every robot outside the goal tolerance at the
end: its distance, how far it moved over the last 300 steps, the share of steps on which the
mask refused the network's own argmax (the mask decided) and the share of steps it spun
(motion 0, in place). Run from the repository root::

    python results/mappo_masked/stalls.py --runs seed0 seed1 seed2 --episodes 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from swarm_env.evaluation.sweep import read_lines  # noqa: E402
from swarm_env.parking_v0 import parallel_env  # noqa: E402
from train.benchmarl_policy import BenchMARLController  # noqa: E402

HERE = Path(__file__).resolve().parent
#: Steps at the end of an episode over which a robot's travel is measured.
TAIL = 300


def replay(run: Path, line: dict[str, Any]) -> list[dict[str, Any]]:
    """The unparked robots of one failed episode: distance, travel over the last :data:`TAIL` steps, shares of steps.

    Raises:
        ValueError: the replay's final distances differ from the line's (another policy or env).
    """
    env = parallel_env(scenario=line["scenario"], collision="continue")
    env.reset(seed=int(line["seed"]))
    controller = BenchMARLController(env.scenario, model=str(run / "policy.pt"))
    n = env.scenario.n_robots
    refused, spun, path = np.zeros(n), np.zeros(n), []
    for _ in range(line["steps"]):
        poses = env.poses.copy()
        path.append(poses[:, :2])
        own = controller.logits(poses).argmax(dim=-1).numpy()
        refused += ~controller.action_masks(poses)[np.arange(n), own]
        spun += controller.plan(poses).motions[:, 0] == 0
        env.step(controller.act(poses))
    distance = np.linalg.norm(env.poses[:, :2] - env.scenario.goals, axis=1)
    if not np.allclose(distance, line["final_distance"], atol=2e-3):
        raise ValueError(f"replay: final distances {distance} differ from the line's {line['final_distance']}")
    tail = np.asarray(path[-TAIL:])
    travel = np.linalg.norm(np.diff(tail, axis=0), axis=-1).sum(axis=0)
    return [
        {
            "layout": line["scenario"].rsplit("=", 1)[-1],
            "robot": int(i),
            "distance": float(distance[i]),
            "travel": float(travel[i]),
            "refused": float(refused[i] / line["steps"]),
            "spun": float(spun[i] / line["steps"]),
        }
        for i in np.flatnonzero(distance > env.scenario.goal_tolerance)
    ]


def main(argv: list[str] | None = None) -> int:
    """Replay each run's first failures and write ``stalls.md`` here."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", default=["seed0", "seed1", "seed2"], help="run folders here")
    parser.add_argument("--episodes", type=int, default=10, help="failed episodes replayed per run")
    args = parser.parse_args(argv)
    rows = [
        "| run | layout seed | robot | distance (m) | travel, last 300 steps (m) "
        "| steps mask refused own motion | steps spinning |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in args.runs:
        run = HERE / name
        failed = [line for line in read_lines(run / "episodes_heldout.jsonl.gz") if not line["success"]]
        for line in failed[: args.episodes]:
            for r in replay(run, line):
                rows.append(
                    f"| {name} | {r['layout']} | {r['robot']} | {r['distance']:.3f} | {r['travel']:.3f} "
                    f"| {r['refused']:.1%} | {r['spun']:.1%} |"
                )
    text = f"# Unparked robots in failed held-out episodes (first {args.episodes} failures per run)\n\n"
    (HERE / "stalls.md").write_text(text + "\n".join(rows) + "\n")
    print(text + "\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
