"""RL comparison (SPEC sections 7 and 10): one PPO or MaskablePPO policy shared by all robots.

- :mod:`train.adapter`: :class:`~train.adapter.ParkingVecEnv`, the batched simulator as an SB3
  ``VecEnv`` with one sub-environment per robot, and the random-scenario curriculum.
- :mod:`train.policy`: :class:`~train.policy.PPOController` and
  :class:`~train.policy.MaskablePPOController`, a trained ``model.zip`` behind the common
  controller interface (``swarm-eval --controller ppo:PATH`` / ``maskable-ppo:PATH``).
- :mod:`train.safety`: :class:`~train.safety.ShieldedVecEnv`, training behind the safety shield.
- :mod:`train.ppo`: the ``swarm-train`` script (imports the ``rl`` extra only when a run starts).
- :mod:`train.monitoring`: its callbacks (progress, training charts, shared evaluation) and the
  learning-curve figure.

Nothing is imported here, so that ``import train`` does not load torch.
"""
