"""A shared policy's deterministic motions for a whole team, the library's own, without torch's per-call overhead.

``MaskablePPO.predict(obs, action_masks, deterministic=True)`` takes, per robot, the argmax
of a masked categorical's probabilities: the actor's logits (features extractor, policy net,
action head) normalised, masked with ``-1e8``, normalised again, softmax, argmax (the first
index among equal probabilities). On a ``(24, 32)`` batch the arithmetic is negligible; each
torch operation and module call costs 5-20 us of dispatch, so this module keeps the
arithmetic and drops the overhead, in two steps, each exact:

- :class:`ActorPath`: the same torch kernels on the same tensors (so the logits are the
  library's bit for bit), each module's ``forward`` called directly (what calling the module
  does, less its hooks: the team step does not run a hook registered on the actor).
- :func:`masked_argmax`: the argmax of the masked logits in numpy, returned only where it
  provably equals the chain's. Every step of the chain applies one value shared by all of a
  robot's entries (a subtraction, the softmax's shift, its divisor), so, rounding aside, it
  keeps their order; with every ``|logit|`` at most :data:`LARGEST`, masked entries come out
  at probability 0 (``exp(-1e8 + 2 L)`` underflows), the best allowed at ``1 / M`` or more.
  Rounding can only close a gap smaller than the slack ``2^-15 (1 + L + log M)``, ``L`` the
  largest ``|logit|``: float32 roundings of values up to ``8 L + 6 log M`` in the three shifts
  (``2^-23`` relative each, two entries) and an ``exp`` within 8 ulp, ``2^-23 (14 L + 10 log
  M) + 2^-18`` in all. So where every robot's best allowed logit leads its next allowed one by
  more than that (one allowed motion: no gap needed), the chain's argmax is that motion;
  otherwise (a near-tie, a non-finite logit, a ``|logit|`` above :data:`LARGEST`, a robot with
  no allowed motion) :func:`library_mode` runs the chain itself on the same logits.

The controller tries :mod:`train.numpy_actor` first (no torch at all where it can prove the
motions) and this module where it cannot. ``tests/test_policy_batch.py`` checks both against
``MaskablePPO.predict`` and sb3-contrib's masked distribution on team states, random
observations, logits and masks, and constructed near-ties.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel
from stable_baselines3.common.preprocessing import is_image_space
from torch.nn import functional

#: Logits beyond this size go to the chain itself: from 5e7 on, a masked motion's -1e8 could outweigh an
#: allowed one (the chain would pick a masked motion), so the proof needs them well below.
LARGEST = 1e6


class ActorPath:
    """The raw action logits of an sb3 actor-critic policy at an observation batch, as the library computes them.

    Its features extractor (after sb3's preprocessing: ``float()`` for a Box), policy net and
    action head. Where the path is :meth:`plain`, each module's ``forward`` (each layer's, for a
    ``Sequential`` policy net; ``torch.nn.functional.linear`` with the layer's own weight and
    bias for a ``Linear``, what its ``forward`` is) is called directly: the same kernels in the
    same order, less the module calls' dispatch. Otherwise the library's own calls.

    Args:
        policy: the policy; its modules are looked up once (their weights at each call).
    """

    def __init__(self, policy: ActorCriticPolicy) -> None:
        self.policy = policy
        self.mlp, self.extractor, self.head = policy.mlp_extractor, policy.pi_features_extractor, policy.action_net
        self.net = self.mlp.policy_net
        self.layers = list(self.net) if isinstance(self.net, torch.nn.Sequential) else []
        self.modules = [self.extractor, self.net, self.head, *self.layers]
        space = policy.observation_space
        image = policy.normalize_images and is_image_space(space)  # preprocess_obs scales those by 1/255
        self.direct = isinstance(self.net, torch.nn.Sequential) and isinstance(space, spaces.Box) and not image

    def plain(self) -> bool:
        """Whether the policy's actor is the library's plain computation: no replaced module or method.

        Then calling a module is calling its class's ``forward``, which the fast paths (this
        class's and :mod:`train.numpy_actor`'s) rely on. An instance's own ``forward`` (or the
        extractor's ``forward_actor``: a spy, a patch) or a module swapped in sends the step
        through the library's calls. Module hooks are not looked for (torch has no public way to
        list them): the deterministic team step does not run a hook registered on the actor's
        modules; ``model.predict`` and the sampled step do.
        """
        policy = self.policy  # a module's attribute is its registered submodule of that name
        return (
            self.direct
            and not any("forward" in vars(m) for m in self.modules)
            and "forward_actor" not in vars(self.mlp)
            and getattr(policy, "mlp_extractor", None) is self.mlp
            and getattr(policy, "pi_features_extractor", None) is self.extractor
            and getattr(policy, "action_net", None) is self.head
            and getattr(self.mlp, "policy_net", None) is self.net
            and tuple(self.net) == tuple(self.layers)  # modules compare by identity
        )

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        """``(N, M)``: the raw logits at ``obs`` ``(N, obs_dim)``."""
        if not self.plain():
            policy = self.policy
            features = BaseModel.extract_features(policy, obs, policy.pi_features_extractor)
            return policy.action_net(policy.mlp_extractor.forward_actor(features))
        x = self.extractor.forward(obs.float())  # preprocess_obs of a non-image Box
        for layer in (*self.layers, self.head):
            kind = type(layer)
            if kind is torch.nn.Linear:
                x = functional.linear(x, layer.weight, layer.bias)
            elif kind is torch.nn.Tanh:
                x = torch.tanh(x)
            else:
                x = layer(x)
        return x


def chain_slack(size: float, motions: int) -> float:
    """The lead the chain's rounding cannot close: ``2^-15 (1 + L + log M)`` (module docstring).

    Args:
        size: ``L``, a bound on every ``|logit|``.
        motions: ``M``, the number of motions.
    """
    return 2.0**-15 * (1.0 + size + float(np.log(motions)))


def masked_argmax(logits: np.ndarray, masks: np.ndarray | None) -> np.ndarray | None:
    """``(N,)`` int64: the chain's argmax from float32 ``logits`` ``(N, M)`` and ``masks``, or ``None`` where unproven.

    ``None`` (for :func:`library_mode`) where some robot's best allowed logit does not lead its
    next allowed one by the slack of the module docstring, or a logit is not finite or beyond
    :data:`LARGEST`, or a robot has no allowed motion.
    """
    values = logits.astype(np.float64)  # differences of float32 numbers are exact in float64
    size = float(np.abs(values).max())  # L of the robot with the largest (a larger L only widens the slack)
    if masks is not None:
        values = np.where(np.asarray(masks, dtype=bool), values, -np.inf)
    top = np.sort(values, axis=1)[:, -2:]  # per robot the next allowed (-inf: none) and the best
    if not (np.isfinite(top[:, -1]).all() and size <= LARGEST):  # no allowed motion, a NaN (sorted last), inf
        return None
    if values.shape[1] > 1 and float((top[:, 1] - top[:, 0]).min()) <= chain_slack(size, values.shape[1]):
        return None
    return values.argmax(axis=1)


def library_mode(logits: torch.Tensor, masks: np.ndarray | None) -> np.ndarray | None:
    """The chain itself: ``predict(deterministic=True)``'s motions from the raw ``logits``, ``None`` if not finite.

    The masked categorical's operations in its order: normalise, mask with ``-1e8``,
    normalise, softmax, argmax.
    """
    logits = logits - logits.logsumexp(dim=-1, keepdim=True)
    if masks is not None:
        masked = torch.where(torch.as_tensor(masks, dtype=torch.bool), logits, torch.tensor(-1e8))
        logits = masked - masked.logsumexp(dim=-1, keepdim=True)
    if not bool(torch.isfinite(logits).all()):  # the distribution's logits, as the sampling path checks
        return None
    return torch.softmax(logits, dim=-1).argmax(dim=1).numpy()
