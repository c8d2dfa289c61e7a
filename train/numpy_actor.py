"""A team's deterministic motions from a numpy copy of an sb3 actor, used only where provably torch's own.

A 64-64 policy on a ``(24, 32)`` batch is a dozen torch operations whose dispatch (5-20 us
each, more when the caches are cold between two team steps) costs far more than their
arithmetic; numpy runs the same layers in float32 for a fraction of that. The two round
differently (summation orders, ``tanh`` kernels), so :meth:`NumpyActor.mode` returns motions
only where it proves that the library's path (``MaskablePPO.predict(deterministic=True)``:
torch's logits, then the chain of :mod:`train.actor_mode`) picks the same ones, and ``None``
otherwise, for the caller to run the library's path.

**What is proven.** Let ``l`` be the exact (real-arithmetic) logits of the float32
observation. Numpy's float32 logits ``l~`` and torch's ``l^`` each lie within ``E`` of ``l``,
per robot and motion, by the standard forward error analysis: a product with bias over ``k``
inputs errs by at most ``gamma_{k+1} (|W| |h| + |b|)`` (``gamma_n = n u / (1 - n u)``,
``u = 2^-24``, in any summation order, with or without fused multiply-adds); an error ``e`` in
the inputs adds ``e |W|``; through ``tanh`` an error ``P`` in its argument becomes at most
``P`` times ``tanh``'s largest slope on the interval where both arguments lie, plus ``tanh``'s
own rounding; GoalFeatures' unit vector and log err by their own rounding. Two bounds:
:meth:`NumpyActor.coarse_bound` (one number per robot: largest column sums, slope 1; a dot
product) and, where it is too coarse to decide, :meth:`NumpyActor.fine_bound` (per unit: the
products with ``|W|``, each unit's ``tanh`` slope).
So ``|l^ - l~| <= 2 E``, and where every robot's best allowed numpy logit leads each other
allowed one by more than ``2 (E_a + E_b)`` plus the chain's slack
(:func:`train.actor_mode.masked_argmax`, with ``L <= max |l~| + 2 E``), torch's leads by more than
the slack, and the chain's argmax is that motion. A robot with one allowed motion needs no lead.

**What it assumes**: float32 products in IEEE float32 arithmetic (torch's "highest" matmul
precision, checked at each call: no bfloat16 or TF32 shortcuts); ``tanh``, ``log`` and ``exp``
within 8 ulp (:data:`TRANSCENDENTAL`; torch's CPU kernels use SLEEF's 1-ulp functions, numpy's
own accuracy tests hold float32 ``tanh`` to 2 ulp and ``log`` to 4); correctly rounded division.
The bounds are worst cases: on the benchmark's team states ``|l^ - l~|`` stays below 1 % of
``2 E`` (fine), and the coarse bound decides about 99 % of the team steps at N = 24, 90 % at 96.

Supported actors: a flattening or :class:`train.policy.GoalFeatures` extractor, a policy net of
one or more ``Linear`` + ``Tanh`` pairs, a ``Linear`` action head (the PPO, MaskablePPO and
DAgger policies ``swarm-train`` writes); :meth:`NumpyActor.of` returns ``None`` for any other.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor

from train.actor_mode import LARGEST, chain_slack

#: Unit roundoff of float32.
UNIT = 2.0**-24
#: Relative error allowed for a float32 ``tanh``, ``log``, ``exp`` or division (8 ulp).
TRANSCENDENTAL = 2.0**-20
#: GoalFeatures' floor on the goal distance (its ``clamp_min``), in float32 as torch applies it.
DISTANCE_FLOOR = np.float32(1e-4)
#: Margin on a bound for its second-order terms (magnitudes read from computed, not exact, values).
INFLATION = 1.0 + 2.0**-10
#: Rows per product: OpenBLAS threads a float32 product above about 2^18-2^19 multiply-adds, and
#: on a loaded machine its threads cost milliseconds; ``rows x 64 x 64`` stays below.
PRODUCT_SIZE = 2**18


def gamma(n: int) -> float:
    """``gamma_n = n u / (1 - n u)``: the relative error bound of a float32 sum of ``n`` terms."""
    return n * UNIT / (1.0 - n * UNIT)


class NumpyActor:
    """A float32 numpy copy of an sb3 actor giving its deterministic motions, or ``None`` where unproven.

    Args:
        weights: each layer's ``(weight (k, n), bias (n,))``, float32, the hidden layers
            (each followed by ``tanh``) then the action head.
        goal_features: whether the inputs go through :class:`train.policy.GoalFeatures` first.
        owners: ``(module, name)`` of each weight and bias copied (:meth:`current`).
    """

    def __init__(
        self,
        weights: list[tuple[np.ndarray, np.ndarray]],
        goal_features: bool,
        owners: list[tuple[torch.nn.Module, str]],
    ) -> None:
        self.weights = weights
        self.goal_features = goal_features
        # What each weight and bias held when copied, to tell a tensor changed in place (or replaced) at each step.
        self._owners = [(module, name, getattr(module, name)) for module, name in owners]
        self._copied = [tensor.detach().numpy().copy() for *_, tensor in self._owners]
        self.rows = max(1, PRODUCT_SIZE // max(w.size for w, _ in weights))
        self._abs = [(np.abs(w.astype(np.float64)), np.abs(b.astype(np.float64))) for w, b in weights]
        self._gammas = [gamma(w.shape[0] + 1) for w, _ in weights]
        # Relative error of each input (GoalFeatures' unit vector and log: TRANSCENDENTAL; the observation: 0).
        inputs = weights[0][0].shape[0]
        self._input_error = np.zeros(inputs)
        if goal_features:
            self._input_error[-3:] = TRANSCENDENTAL
        # coarse_bound: E = offset + slope x (|h_0| @ first) (class docstring), the first layer's per-row term.
        (w1, b1), g1 = self._abs[0], self._gammas[0]
        self._first = w1.max(axis=1) * (g1 + (1.0 + 2.0 * g1) * self._input_error)  # (k,)
        offset, slope = g1 * float(b1.max()) + TRANSCENDENTAL, 1.0  # S_1 = offset + slope x term
        for (w, b), g in zip(self._abs[1:], self._gammas[1:], strict=True):
            widest = float(w.sum(axis=0).max())
            offset = (g * (1.0 + TRANSCENDENTAL) + offset) * widest + g * float(b.max())
            slope *= widest
            offset += TRANSCENDENTAL  # the next tanh's rounding; removed after the head below
        self._offset, self._slope = offset - TRANSCENDENTAL, slope
        self._motions = weights[-1][1].size

    @classmethod
    def of(cls, policy: ActorCriticPolicy, goal_features: type | None = None) -> NumpyActor | None:
        """The numpy copy of ``policy``'s actor, or ``None`` for an architecture this module does not cover.

        Args:
            policy: the sb3 actor-critic policy.
            goal_features: the class :class:`train.policy.GoalFeatures` (passed in, so that this
                module does not import its caller); unset: only a flattening extractor is covered.
        """
        extractor = policy.pi_features_extractor
        covered = (FlattenExtractor,) if goal_features is None else (FlattenExtractor, goal_features)
        if type(extractor) not in covered or len(policy.observation_space.shape) != 1:
            return None
        modules = list(policy.mlp_extractor.policy_net)
        pairs = [modules[k : k + 2] for k in range(0, len(modules), 2)]
        shapes = [len(p) == 2 and type(p[0]) is torch.nn.Linear and type(p[1]) is torch.nn.Tanh for p in pairs]
        if not pairs or not all(shapes) or type(policy.action_net) is not torch.nn.Linear:
            return None
        linears = [p[0] for p in pairs] + [policy.action_net]
        tensors = [t for m in linears for t in (m.weight, m.bias)]
        if any(t is None or t.dtype != torch.float32 or t.device.type != "cpu" for t in tensors):
            return None  # the bound is float32's; a model on an accelerator stays with torch
        weights = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in linears]
        # Finite, and far from float32's range even summed over a layer (so no product overflows).
        if not all(float(np.abs(w).sum(axis=0).max() + np.abs(b).max()) <= LARGEST for w, b in weights):
            return None
        owners = [(m, name) for m in linears for name in ("weight", "bias")]
        return cls(weights, goal_features is not None and type(extractor) is goal_features, owners)

    def current(self) -> bool:
        """Whether the policy still holds the weight tensors copied, with the values copied (compared exactly)."""
        return all(
            getattr(module, name) is tensor and np.array_equal(tensor.detach().numpy(), copied)
            for (module, name, tensor), copied in zip(self._owners, self._copied, strict=True)
        )

    def forward(self, obs: np.ndarray) -> list[np.ndarray]:
        """Every layer's input at float32 observations ``(N, obs_dim)`` (the features first), then the logits."""
        h = obs
        if self.goal_features:  # train.policy.GoalFeatures in float32: clamp, divide, log, as torch does
            distance = np.maximum(obs[:, 4:5], DISTANCE_FLOOR)
            h = np.concatenate([obs, obs[:, 2:4] / distance, np.log(distance)], axis=1)
        values = [h]
        *hidden, (w, b) = self.weights
        for weight, bias in hidden:
            values.append(np.tanh(values[-1] @ weight + bias))
        return [*values, values[-1] @ w + b]

    def coarse_bound(self, features: np.ndarray) -> np.ndarray | None:
        """``(N, 1)``: one ``E`` per robot for all its motions (largest column sums, ``tanh``'s slope 1).

        ``None`` where the first layer's sums of ``|h| |W|`` may exceed ``1 / gamma`` (about
        5e5): below that, and with every layer's column sums at most
        :data:`~train.actor_mode.LARGEST`, no float32 product of either side overflows.
        """
        term = np.abs(features) @ self._first  # (N,)
        if not float(term.max()) <= 1.0:
            return None
        return (INFLATION * (self._offset + self._slope * term))[:, None]

    def fine_bound(self, values: list[np.ndarray]) -> np.ndarray:
        """``(N, M)``: ``E`` per robot and motion, from each unit's error and ``tanh``'s slope there.

        With ``P`` a unit's error before ``tanh`` (both arguments within ``2 P`` of numpy's, whose
        ``tanh`` is ``t``), the slope there is at most ``1 - max(0, |t| - 2 P - TRANSCENDENTAL)^2``.
        """
        error = np.abs(values[0]) * self._input_error  # (N, k)
        for (w, b), g, h, out in zip(self._abs, self._gammas, values[:-1], values[1:], strict=True):
            # Torch's inputs are within `error` of the exact ones, numpy's too: |h_torch| <= |h| + 2 error.
            error = (g * np.abs(h) + (1.0 + 2.0 * g) * error) @ w + g * b
            if out is not values[-1]:
                slope = 1.0 - np.maximum(np.abs(out) - 2.0 * error - TRANSCENDENTAL, 0.0) ** 2
                error = slope * error + TRANSCENDENTAL
        return INFLATION * error

    def mode(self, obs: np.ndarray, masks: np.ndarray | None) -> np.ndarray | None:
        """``(N,)`` int64: the library's deterministic motions at ``obs`` with ``masks`` ``(N, M)``, or ``None``.

        ``None`` where, even with the fine bound, some robot's best allowed motion does not lead
        by the proven margin, or torch's matmul precision is not IEEE float32: the caller runs
        the library's path.
        """
        if torch.get_float32_matmul_precision() != "highest":
            return None
        obs = np.asarray(obs, dtype=np.float32)
        motions = []
        # Absurd observations (1e38) overflow here: such a batch fails the checks and goes to torch, which names it.
        with np.errstate(over="ignore", invalid="ignore"):
            for start in range(0, len(obs), self.rows):
                rows = slice(start, start + self.rows)
                chosen = self._mode_rows(obs[rows], None if masks is None else np.asarray(masks[rows], dtype=bool))
                if chosen is None:
                    return None
                motions.append(chosen)
        return motions[0] if len(motions) == 1 else np.concatenate(motions)

    def _mode_rows(self, obs: np.ndarray, allowed: np.ndarray | None) -> np.ndarray | None:
        values = self.forward(obs)
        coarse = self.coarse_bound(values[0])
        if coarse is None:  # inputs so large that a product might overflow: torch names what follows
            return None
        logits = values[-1].astype(np.float64)  # differences of float32 numbers are exact in float64
        if allowed is not None:
            logits = np.where(allowed, logits, -np.inf)
        size = float(np.abs(values[-1]).max())  # the largest |logit|, masked ones included
        if logits.shape[1] == 1:  # one motion: nothing to compare
            return np.zeros(len(logits), dtype=np.int64) if self._slack(size, coarse) is not None else None
        top = np.sort(logits, axis=1)[:, -2:]  # per robot the runner-up allowed (-inf: none) and the best
        if not np.isfinite(top[:, 1]).all():  # a robot with no allowed motion, or a NaN (sorted last)
            return None
        slack = self._slack(size, coarse)
        if slack is not None and float((top[:, 1] - top[:, 0] - 4.0 * coarse[:, 0]).min()) > slack:
            return logits.argmax(axis=1)
        fine = self.fine_bound(values)
        slack = self._slack(size, fine)
        if slack is None:
            return None
        best = logits.argmax(axis=1)
        rows = np.arange(len(logits))
        rival = np.sort(logits + 2.0 * fine, axis=1)[:, -2]  # the second-highest upper end
        lead = logits[rows, best] - 2.0 * fine[rows, best] - rival
        return best if float(lead.min()) > slack else None

    def _slack(self, size: float, bound: np.ndarray) -> float | None:
        """The chain's slack for torch's logits (at most ``size + 2 E`` in size), ``None`` where the proof stops."""
        largest = float(bound.max())
        if not (largest <= 1.0 and size + 2.0 * largest <= LARGEST):  # NaN, or logits near the masks' -1e8
            return None
        return chain_slack(size + 2.0 * largest, self._motions)
