"""Write ``settings.json`` for a MaskablePPO (or PPO) run stopped at its 1 M robot-step checkpoint.

The runs here follow ``results/maskable_seeds``: the reference command, asked for 3 M robot-steps
(so the learning rate anneals as the reference's did) and stopped when its 999,984-step
checkpoint appears; a stopped run writes no ``settings.json``. This records the flags as
``swarm-train`` parses them, the env settings they give (the action masks in the infos for
``--algo maskable-ppo`` or ``--shield``) and the wall time, in the layout of
``results/maskable_seeds/seedS/settings.json``. Run from the repository root::

    python results/reward_ablation/record.py RUN_DIR WALL_SECONDS -- SWARM_TRAIN_FLAGS...
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from swarm_env.evaluation.flags import dataclass_from_args  # noqa: E402
from train.ppo import TrainSettings, build_parser, run_prefix  # noqa: E402

STEPS = 999_984


def main(argv: list[str]) -> int:
    """Parse ``RUN_DIR WALL -- FLAGS`` and write ``RUN_DIR/settings.json``."""
    if len(argv) < 3 or argv[2] != "--":
        raise SystemExit("usage: record.py RUN_DIR WALL_SECONDS -- SWARM_TRAIN_FLAGS...")
    run, wall, flags = Path(argv[0]), float(argv[1]), argv[3:]
    settings = dataclass_from_args(TrainSettings, build_parser().parse_args(flags))
    checkpoint = f"checkpoints/{run_prefix(settings.algo)}_{STEPS}_steps.zip"
    masked = settings.algo in ("maskable-ppo", "dagger") or settings.shield  # as train.ppo.make_env builds it
    record = {
        "settings": dataclasses.asdict(settings),
        "scenario_name": settings.scenario,
        "num_envs": settings.n_envs * 3,
        "timesteps_done": STEPS,
        "wall_time_s": round(wall, 1),
        "stopped": f"at the {STEPS:,} robot-step checkpoint ({checkpoint}, copied to "
        "model.zip), as the reference run in results/rl/maskable; wall time from the start of the command to that "
        "checkpoint's file",
        "task": {**settings.task_overrides(), "action_mask": masked},
    }
    (run / "settings.json").write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
