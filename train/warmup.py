"""Starting PPO / MaskablePPO from a cloned policy: ``--value-warmup`` and ``--init-temperature``.

``--value-warmup``: the first rollouts of a run train the value network only.

A policy copied in with ``--init`` (a DAgger run's, :mod:`train.dagger`) comes with a value
network that never learned: DAgger fits the action logits alone. PPO's first updates would then
follow advantages computed from an arbitrary baseline, and on a policy this sharp (the expert's
labels are fitted to 99.5 %) a few such updates can undo what cloning learned. The callback
freezes every policy parameter outside the value path while ``num_timesteps`` is within the
warm-up, so those rollouts move only the critic (PPO's ratio stays 1, the clipped policy loss and
the entropy bonus have no trainable input); afterwards the whole network trains as usual.

``--init-temperature T``: the loaded policy's action logits are divided by ``T`` (its output
layer's weights and bias), which keeps the most probable motion of every state, so the
deterministic policy the evaluator runs is unchanged, and flattens the distribution PPO samples
from. A cloned policy puts nearly all its probability on one motion (an entropy of about 0.013
nats on the training states of a DAgger run's start): PPO's samples then almost never differ
from that motion and its updates barely move it (approximate KL about 1e-4 per update).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stable_baselines3.common.callbacks import BaseCallback

if TYPE_CHECKING:
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy


def value_parameters(policy: ActorCriticPolicy) -> list[torch.nn.Parameter]:
    """The parameters only the value estimate depends on: the value MLP and its output layer.

    A features extractor shared by both heads is left out: it feeds the actor too.
    """
    params = list(policy.mlp_extractor.value_net.parameters()) + list(policy.value_net.parameters())
    if not policy.share_features_extractor:
        params += list(policy.vf_features_extractor.parameters())
    return params


def set_actor_frozen(policy: ActorCriticPolicy, frozen: bool) -> None:
    """Stop (or restart) gradients into every parameter outside :func:`value_parameters`."""
    value = {id(p) for p in value_parameters(policy)}
    for param in policy.parameters():
        if id(param) not in value:
            param.requires_grad_(not frozen)


class ValueWarmup(BaseCallback):
    """Trains only the value network on the rollouts collected within the first ``robot_steps``.

    SB3 calls ``_on_rollout_end`` after a rollout and before the update on it, so the update on
    a rollout that ended at or before ``robot_steps`` moves only the critic.

    Args:
        robot_steps: length of the warm-up in robot-steps (SB3 timesteps); 0 disables it.

    Raises:
        ValueError: ``robot_steps`` is negative.
    """

    def __init__(self, robot_steps: int) -> None:
        super().__init__()
        if robot_steps < 0:
            raise ValueError(f"value_warmup: expected a count >= 0, got {robot_steps!r}")
        self.robot_steps = robot_steps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        frozen = self.num_timesteps <= self.robot_steps
        set_actor_frozen(self.model.policy, frozen)
        self.logger.record("charts/value_warmup", int(frozen))

    def _on_training_end(self) -> None:
        set_actor_frozen(self.model.policy, False)  # the saved model trains as a whole if loaded again


def soften_policy(policy: ActorCriticPolicy, temperature: float) -> None:
    """Divide the policy's action logits by ``temperature`` (its output layer), keeping every argmax.

    Raises:
        ValueError: ``temperature`` is not a positive number.
    """
    import torch

    if isinstance(temperature, bool) or not isinstance(temperature, (int, float)) or not temperature > 0:
        raise ValueError(f"init_temperature: expected a number > 0, got {temperature!r}")
    with torch.no_grad():
        policy.action_net.weight.div_(temperature)
        policy.action_net.bias.div_(temperature)
