"""DAgger from the learner's own stalled team states: ``python -m train.stall_dagger``.

A learned policy fails at N = 24 by stalling (:mod:`train.stalls`): robots spin in place metres
from their goals, where the expert would arc at some heading of the spin and the policy's
probability of the arc stays near zero. The team curriculum's DAgger rounds (16 episodes at
once, cut at 600 steps) rarely reach those states: N = 24 parks at about 800 steps. This run
labels them directly.

1. **Harvest**: the warm-start policy drives generated training layouts (``--harvest-robots``
   robots, ``--harvest-obstacles`` obstacles, arena ``default_arena_size(N)`` times the
   curriculum's factor, generator seeds in the curriculum's range, never an evaluated one)
   deterministically for ``--harvest-max-steps``; the final team poses of every episode that
   did not park become a start: a scenario with those poses as starts and the layout's goals
   and obstacles (:func:`train.stalls.stalled_scenario`).
2. **DAgger rounds** (:func:`train.dagger.collect`): each episode starts from a harvested
   stall with probability ``--stall-probability``, otherwise from the team curriculum
   (:class:`train.curriculum.Curriculum`, ``--robots`` drawn per episode, thesis mixed in);
   ``--expert`` labels every visited state, the learner's motion is executed with probability
   ``1 - beta ** r`` in round ``r = 1..R`` (no behaviour-cloning round: the learner starts
   trained); after each round the policy is fitted (:class:`train.dagger.PolicyLearner`) to
   all labels so far.

The policy starts from ``--init`` (a MaskablePPO ``model.zip``) and is written to
``OUT/model.zip`` in the same format (``maskable-ppo:OUT/model.zip``), with ``OUT/settings.json``
(every setting, the harvest's seeds and outcome, per round robot-steps, expert calls, agreement).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import Scenario
from swarm_env.validation import check_int, check_number
from train.curriculum import Curriculum
from train.dagger import Labels, PolicyLearner, collect, fit_round
from train.stalls import stalled_scenario


@dataclass(frozen=True)
class StallStarts:
    """Episodes from harvested stalled team states with probability ``probability``, else from ``curriculum``.

    Attributes:
        stalls: the stalled scenarios (starts at the stalled poses).
        probability: chance that an episode starts from a stall.
        curriculum: the other episodes' source.
    """

    stalls: tuple[Scenario, ...]
    probability: float
    curriculum: Curriculum

    def __post_init__(self) -> None:
        if not 0.0 <= check_number("probability", self.probability) <= 1.0:
            raise ValueError(f"probability: expected a number in [0, 1], got {self.probability!r}")
        if self.probability > 0 and not self.stalls:
            raise ValueError("stalls: no stalled state to start from, with a stall probability above 0")

    def draw(self, rng: np.random.Generator) -> tuple[Scenario, str]:
        """One episode's scenario (no disturbance on a stall) and its disturbance's name."""
        if self.probability > 0 and rng.random() < self.probability:  # at 0 the curriculum's own draws
            return self.stalls[int(rng.integers(len(self.stalls)))], "none"
        return self.curriculum.draw(rng)


def harvest(
    model: Any, robots: int, obstacles: int, layouts: int, max_steps: int, rng: np.random.Generator
) -> tuple[list[Scenario], list[dict[str, Any]]]:
    """The stalled team states of ``model`` on ``layouts`` generated training layouts; and one record per layout.

    Args:
        model: the MaskablePPO model, run deterministically under the env's masks.
        robots: team size.
        obstacles: obstacles per layout.
        layouts: layouts to drive.
        max_steps: episode cap; a layout not parked by then gives its final poses as a stall.
        rng: draws the arena factor and generator seed of each layout (the curriculum's ranges).
    """
    from train.policy import MaskablePPOController

    # The curriculum's own layouts at one team size and obstacle count (a one-value range draws nothing).
    source = Curriculum(robots=(robots,), min_obstacles=obstacles, max_obstacles=obstacles, mix_in_probability=0.0)
    stalls, records = [], []
    for _ in range(layouts):
        scenario = source.layout(rng)
        name = scenario.name
        episode = run_episode(MaskablePPOController(scenario, model=model), scenario, 0, max_steps=max_steps)
        distance = np.asarray(episode.record["final_distance"])
        unparked = int((distance > scenario.goal_tolerance).sum())
        records.append({"scenario": name, "success": episode.record["success"], "unparked": unparked})
        if unparked and not episode.record["collisions"]:
            stalls.append(stalled_scenario(scenario, episode.trajectory[-1]))
    return stalls, records


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line, checked."""
    parser = argparse.ArgumentParser(prog="python -m train.stall_dagger", description=__doc__.split("\n")[0])
    parser.add_argument("--init", required=True, help="the MaskablePPO model.zip to start from")
    parser.add_argument("--expert", default="distributed", help="the registered controller that labels")
    parser.add_argument("--harvest-robots", type=int, default=24)
    parser.add_argument("--harvest-obstacles", type=int, default=4)
    parser.add_argument("--harvest-layouts", type=int, default=16)
    parser.add_argument("--harvest-max-steps", type=int, default=1000)
    parser.add_argument("--stall-probability", type=float, default=0.5)
    parser.add_argument("--robots", type=int, nargs="+", default=[3, 6, 12, 24], help="team curriculum's sizes")
    parser.add_argument("--max-obstacles", type=int, default=4, help="team curriculum's most obstacles")
    parser.add_argument("--rounds", type=int, default=4, help="DAgger rounds (beta ** r, r = 1..R)")
    parser.add_argument("--beta", type=float, default=0.5)
    parser.add_argument("--timesteps", type=int, default=240_000, help="robot-steps over all rounds")
    parser.add_argument("--episode-steps", type=int, default=400, help="cap of every training episode")
    parser.add_argument("--slots", type=int, default=8, help="episodes stepped together")
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--epochs", type=int, default=4, help="passes over all labels after each round")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    for name in ("harvest_robots", "harvest_layouts", "harvest_max_steps", "rounds", "timesteps", "episode_steps"):
        check_int(name, getattr(args, name), 1)
    for name in ("slots", "batch_size", "epochs", "max_obstacles"):
        check_int(name, getattr(args, name), 0 if name == "max_obstacles" else 1)
    check_int("harvest_obstacles", args.harvest_obstacles, 0)
    check_int("seed", args.seed, 0)
    check_number("learning_rate", args.learning_rate, positive=True)
    if not 0.0 <= check_number("beta", args.beta) <= 1.0:
        raise ValueError(f"beta: expected a number in [0, 1], got {args.beta!r}")
    return args


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """One run: harvest, rounds, ``OUT/model.zip`` and ``OUT/settings.json``; returns the record."""
    import torch
    from sb3_contrib import MaskablePPO

    from train.policy import load_model

    args = parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = load_model(args.init, MaskablePPO)
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    stalls, harvested = harvest(
        model, args.harvest_robots, args.harvest_obstacles, args.harvest_layouts, args.harvest_max_steps, rng
    )
    harvest_s = time.perf_counter() - start
    print(f"stall_dagger: harvest: {len(stalls)} stalls of {len(harvested)} layouts in {harvest_s:.0f} s", flush=True)
    source = StallStarts(
        tuple(stalls),
        args.stall_probability if stalls else 0.0,
        Curriculum(robots=tuple(args.robots), max_obstacles=args.max_obstacles),
    )
    learner = PolicyLearner(model, args.learning_rate, args.batch_size, args.epochs, args.seed)
    per_round = -(-args.timesteps // args.rounds)
    parts: list[Labels] = []
    history = []
    for r in range(1, args.rounds + 1):
        begin = time.perf_counter()
        beta = args.beta**r
        rollouts = collect(source, learner, args.expert, per_round, beta, rng, args.slots, args.episode_steps)
        entry = fit_round(learner, parts, rollouts, r, beta, begin)
        entry["arc_labels"] = int((rollouts.labels.motions != 0).sum())
        history.append(entry)
        print(f"stall_dagger: round {r}: {json.dumps(entry)}", flush=True)
    model.save(out / "model.zip")
    record = {
        "settings": vars(args),
        "harvest": {"wall_s": round(harvest_s, 1), "stalls": len(stalls), "layouts": harvested},
        "timesteps_done": sum(e["robot_steps"] for e in history),
        "expert_calls": sum(e["expert_calls"] for e in history),
        "wall_time_s": round(time.perf_counter() - start, 1),
        "rounds": history,
    }
    (out / "settings.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


if __name__ == "__main__":
    main()
