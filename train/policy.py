"""The trained PPO policy behind the common controller interface (``swarm-eval --controller ppo:PATH``).

Every robot builds its observation with the task's own code (:class:`swarm_env.task.Task`,
the observation of the env and of the batched simulator) and the shared policy maps the
stacked ``(N, obs_dim)`` batch to one motion per robot. A reactive policy has no horizon:
the plan is the first motion of each robot, ``modes`` ``(N, 1)``, like the tube and greedy.

``maskable-ppo:PATH`` (:class:`MaskablePPOController`) loads an sb3-contrib MaskablePPO model and
masks its motions with the env's action masks. Sampled motions (``deterministic=False``) come from torch's
global generator, or, with ``sample_seed``, from a generator restarted for each episode from its seed
(:meth:`PPOController.seed`, which the evaluator calls). Both controllers expose ``probabilities(poses)``, the
policy's ``(N, M)`` action distribution, which the safety shield uses to break ties.

A policy that cannot give a number is caught where it shows: a model whose weights are not all
finite is refused when it loads (every step would be NaN: nothing of it is worth running), and a
step whose action logits come out NaN or infinite from finite weights (an observation that
overflows them) raises a ``ValueError`` naming the policy, the robots and the value, which the
evaluator records as a failed step (:func:`swarm_env.evaluation.runner.run_episode`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.masks import ActionMasker
from swarm_env.scenario import Scenario
from swarm_env.task import Task, TaskSettings
from swarm_env.validation import check_bool, check_int
from train.actor_mode import ActorPath, library_mode, masked_argmax
from train.numpy_actor import NumpyActor

#: TaskSettings fields that shape the observation (the others only shape the reward).
OBSERVATION_FIELDS = ("n_neighbors", "n_obstacles_observed")


@dataclass(frozen=True)
class PPOSettings:
    """Settings of the PPO controller.

    Attributes:
        model: path of the ``model.zip`` written by ``swarm-train`` (``"<memory>"`` for a
            model passed as an object during training).
        deterministic: take the most probable motion (``False``: sample from the policy).
    """

    model: str
    deterministic: bool = True
    sample_seed: int | None = None
    """Sampled motions: each episode draws from a generator seeded with (episode seed, this), so an episode is the
    same whatever ran before it. None: torch's global generator, seeded when the model loads and running on across
    the episodes of one controller. Unused with the most probable motion."""

    def __post_init__(self) -> None:
        check_bool("deterministic", self.deterministic)
        if self.sample_seed is not None:
            check_int("sample_seed", self.sample_seed, 0)


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run the block with torch on one thread (SPEC section 7), then restore the caller's setting.

    A policy this small is slower on several threads (the pool's hand-offs cost more than the
    matrix products), and a process pool of evaluation workers must not oversubscribe the cores.
    Setting and restoring costs well under a microsecond, so it wraps every ``predict``.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def episode_generator(sample_seed: int, seed: int) -> torch.Generator:
    """A torch generator seeded from ``(seed, sample_seed)``: one stream per episode seed and per ``sample_seed``.

    numpy's ``SeedSequence`` mixes the pair, so neighbouring episode seeds give unrelated streams.

    Raises:
        ValueError: a negative ``seed`` (``sample_seed`` is checked by :class:`PPOSettings`).
    """
    check_int("seed", seed, 0)
    state = np.random.SeedSequence([seed, sample_seed]).generate_state(1, np.uint64)[0]
    return torch.Generator().manual_seed(int(state))


def load_model(model: str | Path | BaseAlgorithm, algorithm: type[BaseAlgorithm] = PPO) -> BaseAlgorithm:
    """A model of class ``algorithm`` from a ``model.zip`` path (or the model itself), on CPU.

    Raises:
        ValueError: a directory, a missing file, or a file that is not an archive of ``algorithm``.
    """
    if isinstance(model, algorithm):
        return model
    path = Path(model)
    if path.is_dir():
        raise ValueError(
            f"model: {str(model)!r} is a directory; expected a model.zip (swarm-train writes DIR/model.zip)"
        )
    # SB3 saves "name" as "name.zip"; string concatenation, since Path.with_suffix rejects "." and "..".
    zipped = Path(f"{path}.zip")
    if not path.is_file() and path.suffix != ".zip" and zipped.is_file():
        path = zipped
    if not path.is_file():
        raise ValueError(f"model: file not found: {str(model)!r}")
    try:
        loaded = algorithm.load(path, device="cpu")
    except Exception as err:  # noqa: BLE001 - any unreadable archive is a bad argument
        raise ValueError(
            f"model: {str(model)!r} is not a stable-baselines3 {algorithm.__name__} model.zip ({err})"
        ) from None
    check_finite_weights(loaded, str(model))
    return loaded


def check_finite_weights(model: BaseAlgorithm, label: str) -> None:
    """Refuse a policy with a NaN or infinite weight: it outputs NaN for every observation.

    Raises:
        ValueError: naming the model, the first such tensor and its value.
    """
    for name, tensor in model.policy.state_dict().items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            value = tensor[~torch.isfinite(tensor)].flatten()[0].item()
            raise ValueError(
                f"model: {label!r} has a non-finite weight ({value} in {name}); the policy outputs NaN, retrain it"
            )


class PPOController(Controller):
    """A trained shared policy: one ``model.predict`` on all robots' observations per step."""

    name = "ppo"
    settings_class = PPOSettings
    argument = "model"
    #: The SB3 algorithm class of the archives this controller loads.
    algorithm: type[BaseAlgorithm] = PPO

    def __init__(
        self,
        scenario: Scenario | str | Path,
        model: str | Path | BaseAlgorithm,
        deterministic: bool = True,
        **settings: Any,
    ) -> None:
        """Load the policy and check it fits the scenario.

        Args:
            scenario: the task the policy controls.
            model: ``model.zip`` path, or a PPO object (used by the training-time evaluation).
            deterministic: most probable motion (default) or a sample.
            **settings: none other; rejected by name.

        Raises:
            ValueError: missing or unreadable file, or a model whose observation or action
                space does not match the scenario (naming both shapes).
        """
        super().__init__(scenario)
        label = "<memory>" if isinstance(model, BaseAlgorithm) else str(model)
        self.settings = build_settings(
            self.settings_class, self.name, self.scenario, {"model": label, "deterministic": deterministic, **settings}
        )
        self.model = load_model(model, self.algorithm)
        # After loading, which reseeds torch's global generator: the sampled motions' own generator, or None for it.
        sample_seed = self.settings.sample_seed
        self.generator = None if sample_seed is None else episode_generator(sample_seed, 0)
        self.model.policy.set_training_mode(False)  # as model.predict sets it
        self.actor = ActorPath(self.model.policy)
        self.numpy_actor = NumpyActor.of(self.model.policy, GoalFeatures)
        saved = getattr(self.model, "swarm_task", None) or {}
        self.task_settings = TaskSettings(**{k: saved[k] for k in OBSERVATION_FIELDS if k in saved})
        self.task = Task(self.scenario, self.task_settings, 1)
        expected_obs = (self.task_settings.obs_dim,)
        if not isinstance(self.model.observation_space, spaces.Box) or self.model.observation_space.shape != (
            expected_obs
        ):
            raise ValueError(
                f"model: {label!r} observes {self.model.observation_space}, but scenario {self.scenario.name!r} "
                f"gives per-robot observations of shape {expected_obs}"
            )
        n_motions = self.scenario.robot.n_motions
        action_space = self.model.action_space
        if not isinstance(action_space, spaces.Discrete) or int(action_space.n) != n_motions:
            raise ValueError(
                f"model: {label!r} acts in {action_space}, but scenario {self.scenario.name!r} has "
                f"{n_motions} motions (Discrete({n_motions}))"
            )

    def seed(self, seed: int) -> None:
        """Restart the sampled motions' generator for the episode of seed ``seed`` (when ``sample_seed`` is set)."""
        if self.settings.sample_seed is not None:
            self.generator = episode_generator(self.settings.sample_seed, seed)

    def observations(self, poses: np.ndarray) -> np.ndarray:
        """Per-robot observations ``(N, obs_dim)`` at ``poses`` ``(N, 3)``, the env's own code."""
        batch = np.asarray(poses, dtype=np.float64)[None]  # (1, N, 3)
        return self.task.observe(batch, self.task.measure(batch))[0]

    def predict_kwargs(self, poses: np.ndarray) -> dict[str, Any]:
        """Extra arguments of ``model.predict`` and of the policy's distribution at ``poses`` (none for PPO)."""
        return {}

    def plan(self, poses: np.ndarray) -> Plan:
        """One motion per robot from the shared policy; cost = sum of squared goal distances, eq. (9).

        Raises:
            ValueError: an observation or the policy's action logits are not finite (naming the
                policy, the robots and the value).
        """
        obs = self.observations(poses)
        bad = np.flatnonzero(~np.isfinite(obs).all(axis=1))
        if bad.size:
            value = obs[bad[0]][~np.isfinite(obs[bad[0]])][0]
            raise ValueError(
                f"{self.name}: {self.settings.model!r}: the observation of robots {bad.tolist()} is not finite "
                f"({value}) at poses {np.asarray(poses)[bad[0]].tolist()}"
            )
        # model.predict's own steps, on the whole team's batch, with the logits checked between them (here,
        # not only by torch's argument checks: importing torchrl switches those off for the whole process).
        policy = self.model.policy
        if self.settings.deterministic:
            actions, finite = self._mode(obs, self.predict_kwargs(poses).get("action_masks"))
        else:
            tensor, _ = policy.obs_to_tensor(obs)
            with one_torch_thread(), torch.no_grad():
                try:
                    distribution = policy.get_distribution(tensor, **self.predict_kwargs(poses))
                except ValueError as error:  # torch's argument checks, where on, refuse non-finite logits
                    raise self._logits_error(obs) or error from None
                finite = bool(torch.isfinite(distribution.distribution.logits).all())
                # Sampling from non-finite logits raises torch's own error: the step's error is named first.
                actions = self._sample(distribution.distribution.probs) if finite else None
        if not finite:
            raise self._logits_error(obs) or ValueError(f"{self.name}: {self.settings.model!r}: non-finite logits")
        cost = float(np.sum((np.asarray(poses)[:, :2] - self.scenario.goals) ** 2))
        return Plan(np.asarray(actions, dtype=np.int64).reshape(-1, 1), cost, "feasible")

    def _sample(self, probs: torch.Tensor) -> np.ndarray:
        """One motion per robot drawn from ``probs`` ``(N, M)``: ``Categorical.sample`` on the episode's generator.

        ``Categorical.sample`` is ``torch.multinomial(probs, 1, True)`` on the global generator; the same call on
        the episode's generator draws the same motions from the same generator state (``tests/test_policy_seed.py``).
        """
        return torch.multinomial(probs, 1, True, generator=self.generator)[:, 0].numpy()

    def _mode(self, obs: np.ndarray, masks: np.ndarray | None) -> tuple[np.ndarray | None, bool]:
        """The library's deterministic motions at ``obs`` and whether the logits are finite.

        ``predict(deterministic=True)`` takes the argmax of the (masked) categorical's
        probabilities. A numpy copy of the actor gives them where it proves them torch's
        (:mod:`train.numpy_actor`); elsewhere torch's logits from the same kernels without the
        module calls' overhead, and their masked argmax in numpy where provably the chain's, the
        chain itself otherwise (:mod:`train.actor_mode`). The motions are the library's bit for
        bit (``tests/test_policy_batch.py``).
        """
        if self.numpy_actor is not None and self.actor.plain():  # no replaced method: numpy computes what torch would
            if not self.numpy_actor.current():  # weights changed in place
                self.numpy_actor = NumpyActor.of(self.model.policy, GoalFeatures)
            motions = None if self.numpy_actor is None else self.numpy_actor.mode(obs, masks)
            if motions is not None:
                return motions, True
        with one_torch_thread(), torch.inference_mode():
            logits = self.actor(torch.as_tensor(obs))
            motions = masked_argmax(logits.numpy(), masks)
            if motions is None:
                motions = library_mode(logits, masks)
            return motions, motions is not None

    def _logits_error(self, obs: np.ndarray) -> ValueError | None:
        """The error for non-finite action logits at ``obs`` (the policy's own layers), or ``None``."""
        policy = self.model.policy
        tensor, _ = policy.obs_to_tensor(obs)
        with one_torch_thread(), torch.no_grad():
            logits = self.actor(tensor).numpy()
        bad = np.flatnonzero(~np.isfinite(logits).all(axis=1))
        if not bad.size:
            return None
        value = logits[bad[0]][~np.isfinite(logits[bad[0]])][0]
        weights = all(bool(torch.isfinite(t).all()) for t in policy.state_dict().values() if t.is_floating_point())
        cause = "from finite weights: they overflow" if weights else "from non-finite weights"
        return ValueError(
            f"{self.name}: {self.settings.model!r}: the policy's action logits of robots {bad.tolist()} are not finite "
            f"({value}) at finite observations, {cause}"
        )

    def probabilities(self, poses: np.ndarray) -> np.ndarray:
        """``(N, M)``: the policy's probability of each motion for each robot (a safety shield's tie-break)."""
        obs, _ = self.model.policy.obs_to_tensor(self.observations(poses))
        with one_torch_thread(), torch.no_grad():
            distribution = self.model.policy.get_distribution(obs, **self.predict_kwargs(poses))
            return distribution.distribution.probs.numpy().astype(np.float64)


class MaskablePPOController(PPOController):
    """A trained sb3-contrib MaskablePPO policy, its motions masked by the env's action masks (SPEC section 10).

    The masks are those of ``action_mask=True`` in the env, computed here from the poses with
    :class:`swarm_env.masks.ActionMasker` on the evaluated scenario (its disturbance bound), so
    the policy only ever picks motions that are safe whatever the neighbours do.
    ``swarm-eval --controller maskable-ppo:PATH``.
    """

    name = "maskable-ppo"

    def __init__(
        self,
        scenario: Scenario | str | Path,
        model: str | Path | BaseAlgorithm,
        deterministic: bool = True,
        **settings: Any,
    ) -> None:
        """As :class:`PPOController`, for a MaskablePPO ``model.zip``."""
        from sb3_contrib import MaskablePPO

        self.algorithm = MaskablePPO
        super().__init__(scenario, model, deterministic, **settings)
        self.masker = ActionMasker(self.scenario)

    def action_masks(self, poses: np.ndarray) -> np.ndarray:
        """``(N, M)`` bool: the motions each robot may take at ``poses`` (:class:`swarm_env.masks.ActionMasker`)."""
        return self.masker(np.asarray(poses, dtype=np.float64)[None])[0].astype(bool)

    def predict_kwargs(self, poses: np.ndarray) -> dict[str, Any]:
        """The action masks at ``poses``, for ``predict`` and the masked distribution."""
        return {"action_masks": self.action_masks(poses)}


class GoalFeatures(BaseFeaturesExtractor):
    """The env's observation plus the goal's direction (unit vector) and log-distance.

    Goal coordinates in metres shrink by two orders of magnitude between the start (a few
    metres) and the goal tolerance (5 cm), so an MLP fed only the raw coordinates sees nearly
    the same input in every direction close to the goal and cannot aim for the last few
    centimetres. The unit vector ``(x, y) / d`` (observation entries 2-4) keeps the direction at
    full scale at any distance; ``log(d)`` resolves the distance near zero. Part of the policy
    network (saved in ``model.zip``), computed from the observation alone.
    """

    def __init__(self, observation_space: spaces.Box) -> None:
        super().__init__(observation_space, features_dim=int(observation_space.shape[0]) + 3)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        goal, distance = observations[:, 2:4], observations[:, 4:5].clamp_min(1e-4)
        return torch.cat([observations, goal / distance, torch.log(distance)], dim=1)


def load_policy_weights(model: BaseAlgorithm, path: str | Path) -> None:
    """Copy the policy network of the ``model.zip`` at ``path`` into ``model`` (``--init``).

    A DAgger run, a ``ppo`` or a ``maskable-ppo`` run can seed either algorithm: their policies
    have the same parameters when ``--net-arch`` and ``--goal-features`` agree.

    Raises:
        ValueError: a missing or unreadable file, another observation layout or action space,
            or a network of another shape, naming ``init``.
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    if not Path(path).is_file():
        raise ValueError(f"init: file not found: {str(path)!r}")
    try:
        data, params, _ = load_from_zip_file(path, device="cpu")
    except Exception as err:  # noqa: BLE001 - any unreadable archive is a bad argument
        raise ValueError(f"init: {str(path)!r} is not a stable-baselines3 model.zip ({err})") from None
    label = str(path)
    saved, own = data.get("swarm_task") or {}, getattr(model, "swarm_task", {})
    for name in OBSERVATION_FIELDS:
        if saved.get(name) != own.get(name):
            raise ValueError(f"init: {label!r} observes with {name} = {saved.get(name)}, this run with {own.get(name)}")
    if data["action_space"].n != model.action_space.n:
        raise ValueError(f"init: {label!r} acts in {data['action_space']}, this run in {model.action_space}")
    try:
        model.policy.load_state_dict(params["policy"])
    except (RuntimeError, KeyError) as err:
        raise ValueError(f"init: {label!r}: its network does not match --net-arch / --goal-features ({err})") from None
