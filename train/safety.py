"""Training behind the safety shield (SPEC section 10): ``swarm-train --shield``.

:class:`ShieldedVecEnv` sits directly on :class:`train.adapter.ParkingVecEnv`: every step, the
joint motion the policy proposes for each episode copy goes through
:meth:`baselines.shield.Shield.shield`, and the simulator executes the shielded one.

**What the rollout buffer stores.** SB3 (and sb3-contrib's MaskablePPO) store the action the
policy sampled, with its log-probability, before the env is stepped; the executed motion never
reaches the buffer. So the shield is part of the environment's transition: the pair
(state, proposed motion) is followed by the reward and the next state of the shielded motion.
That keeps the PPO ratio on-policy (the log-probability in the buffer is that of the action the
policy drew), and a deterministic shield of the state and the proposal keeps the transition
Markov. The price: an overridden proposal is credited with the outcome of a motion the policy
did not choose, so the policy is never taught that its proposal was unsafe (no collision is ever
seen in training); it must be evaluated behind the shield too. Each robot's info carries
``shield_overridden`` and ``executed_motion``.

**Fast path.** When the adapter computes action masks (``action_mask=True``) and the shield's
guarantee is the one-step rule under a multiplicative (or no) disturbance, a joint motion whose
every motion is allowed by its robot's mask is safe by construction (:mod:`swarm_env.masks`:
the worst-case position clears obstacles with ``D_M(m)`` and every neighbour's reachable set
with ``D_M(m) + D_M(m')``, which is the shield's constraint), so the shield would return it
unchanged and is not called. Otherwise the shield decides.

The tie-break between equally few overrides is the lower one-step nominal cost: the wrapper
does not see the policy's probabilities (the evaluator's :class:`baselines.shield.ShieldedController`
uses them when the controller has ``probabilities``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn, VecEnvWrapper

from baselines.shield import Shield
from swarm_env.evaluation.controller import APPLIED_STATUSES, SAFE_MOTION
from swarm_env.scenario import Scenario
from train.adapter import ParkingVecEnv


class ShieldedVecEnv(VecEnvWrapper):
    """The adapter with each copy's joint motion passed through the safety shield.

    Args:
        venv: the adapter itself (the shield needs each copy's poses and scenario), not a
            wrapper of it; put ``VecMonitor``/``VecNormalize`` around this wrapper.
        **settings: :class:`baselines.shield.ShieldSettings` fields, for every copy's shield.

    Attributes:
        overridden: robot-steps the shield overrode so far.
        robot_steps: robot-steps executed so far.
        fallbacks: copy-steps where the shield found no safe joint motion (every robot spun).

    Raises:
        ValueError: ``venv`` is not a :class:`~train.adapter.ParkingVecEnv`.
    """

    def __init__(self, venv: ParkingVecEnv, **settings: Any) -> None:
        if not isinstance(venv, ParkingVecEnv):
            raise ValueError(f"venv: expected the ParkingVecEnv adapter itself, got {type(venv).__name__}")
        super().__init__(venv)
        self.adapter = venv
        self.shield_settings = dict(settings)
        self._engines: list[Shield | None] = [None] * venv.copies
        self._overridden = np.zeros((venv.copies, venv.n_robots), dtype=bool)
        self._executed = np.zeros((venv.copies, venv.n_robots), dtype=np.int64)
        self.overridden = 0
        self.robot_steps = 0
        self.fallbacks = 0

    def _engine(self, copy: int, scenario: Scenario) -> Shield:
        """Copy ``copy``'s shield; rebuilt when the copy's scenario changed (curriculum), shared otherwise."""
        engine = self._engines[copy]
        if engine is None or engine.scenario is not scenario:
            shared = next((e for e in self._engines if e is not None and e.scenario is scenario), None)
            engine = shared or Shield(scenario, **self.shield_settings)
            self._engines[copy] = engine
        return engine

    def _fast_path(self, engine: Shield) -> bool:
        """Whether mask-allowed joint motions are safe for this shield (one step, spinning undisturbed)."""
        return (
            self.adapter.has_masks
            and engine.settings.horizon == 1
            and engine.disturbance_bound[SAFE_MOTION] == 0.0
            and engine.scenario.robot.v[SAFE_MOTION] == 0.0
        )

    def shielded(self, proposed: np.ndarray) -> np.ndarray:
        """``(copies, N)`` executed motions for the proposed ones; records which were overridden."""
        executed = proposed.copy()
        masks = self.adapter.action_masks().reshape(*proposed.shape, -1) if self.adapter.has_masks else None
        for c, (scenario, poses) in enumerate(self.adapter.copy_states()):
            engine = self._engine(c, scenario)
            if masks is not None and self._fast_path(engine):
                if np.take_along_axis(masks[c], proposed[c][:, None], axis=1).all():
                    continue
            motions, status, _ = engine.shield(np.array(poses), proposed[c], None)
            if status not in APPLIED_STATUSES:
                self.fallbacks += 1
            executed[c] = motions
        return executed

    def step_async(self, actions: np.ndarray) -> None:
        """Shield the policy's motions ``(num_envs,)`` and hand the executed ones to the adapter."""
        proposed = self.adapter.check_actions(actions)
        self._executed = self.shielded(proposed)
        self._overridden = self._executed != proposed
        self.overridden += int(self._overridden.sum())
        self.robot_steps += proposed.size
        self.venv.step_async(self._executed.reshape(-1))

    def step_wait(self) -> VecEnvStepReturn:
        """The adapter's step, each robot's info with ``shield_overridden`` and ``executed_motion``."""
        obs, rewards, dones, infos = self.venv.step_wait()
        for k, (overridden, executed) in enumerate(zip(self._overridden.flat, self._executed.flat, strict=True)):
            infos[k]["shield_overridden"] = bool(overridden)
            infos[k]["executed_motion"] = int(executed)
        return obs, rewards, dones, infos

    def reset(self) -> np.ndarray:
        """Reset the adapter."""
        return self.venv.reset()

    @property
    def override_rate(self) -> float:
        """Share of robot-steps overridden so far (0 before the first step)."""
        return self.overridden / max(self.robot_steps, 1)
