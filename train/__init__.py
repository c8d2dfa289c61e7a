"""RL comparison (SPEC section 7): one PPO policy shared by all robots.

- :mod:`train.adapter`: :class:`~train.adapter.ParkingVecEnv`, the batched simulator as an SB3
  ``VecEnv`` with one sub-environment per robot, and the random-scenario curriculum.
- :mod:`train.policy`: :class:`~train.policy.PPOController`, a trained ``model.zip`` behind the
  common controller interface (``swarm-eval --controller ppo:PATH``).
- :mod:`train.ppo`: the ``swarm-train`` script (imports the ``rl`` extra only when a run starts).
- :mod:`train.monitoring`: its callbacks (progress, training charts, shared evaluation) and the
  learning-curve figure.

Nothing is imported here, so that ``import train`` does not load torch.
"""
