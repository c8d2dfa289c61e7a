"""The PettingZoo ParallelEnv of the parking task, and its AEC versions.

The simulation, observation and reward live in :mod:`swarm_env.batched`; this module adapts
one episode of :class:`~swarm_env.batched.BatchedParking` (``B = 1``, no auto-reset) to the
PettingZoo Parallel API, so the env and the batched simulator give the same bits for the
same seeds. :mod:`swarm_env.parking_v0` re-exports :func:`env`, :func:`parallel_env` and
:func:`raw_env`.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from swarm_env.batched import BatchedParking, Motions
from swarm_env.scenario import Scenario
from swarm_env.task import ObservationBounds, observation_space, observation_table, resolve, state_space, state_table

RENDER_MODES = ("human", "rgb_array")
#: Joint motions whose prepared forms are kept (a lookup costs less than building and indexing an
#: action array; M ** N joint motions exist, only the ones used are stored).
MOTION_CACHE = 4096
_INTEGER_TYPES = (int, np.integer)


class ParkingEnv(ParallelEnv):
    """Collision-free parking of switched differential wheeled robots.

    ## Description

    ``N`` differential wheeled robots of radius ``R_rob`` must each reach their own parking
    spot among circular obstacles (the seed's parking problem, section 2). A robot can only
    apply one of a finite set of motions, the switching signal ``sigma``: with the seed's
    thesis robot, motion 0 spins on the spot (``v = 0``, ``omega = -3.81 rad/s``) and motion 1
    drives a backward arc of radius 0.2975 m (``v = -0.17 m/s``, ``omega = -0.571 rad/s``).
    Poses follow the exact discretisation of eq. (8) with sampling time ``T = dt``, perturbed
    by the scenario's disturbance (none, multiplicative eq. 5/6, additive eq. 7; bounded or
    gaussian; SPEC section 2) drawn from the env's seeded generator. The task comes from a
    scenario (TOML file, built-in name, ``random:...`` generator name or
    :class:`~swarm_env.scenario.Scenario`), kept as ``env.scenario``.

    ## Action space

    ``Discrete(M)`` per robot, ``M = scenario.robot.n_motions`` (2 for the thesis robot): the
    index of the motion applied for one step. Actions go in a dict ``{{agent: int}}`` holding
    exactly the live agents; anything else (missing or unknown agent, non-integer, out of
    range) raises ``ValueError`` naming the agent and the value.

    ## Observation space

    ``Box(low, high, (5 + 4 * (n_neighbors + n_obstacles_observed),), float32)`` per robot,
    29 entries with the defaults ``n_neighbors = n_obstacles_observed = 3``. Positions are in
    the robot frame: ``x`` along the heading, ``y`` to its left, in metres. Slots list the
    nearest entities first (smallest clearance); when fewer exist, the remaining slots are
    zero, presence flag included. ``R`` is ``R_rob``, ``D = 4 * n_neighbors``.

    {observation_table}

    Every bound is finite and holds: a robot starts in the scenario's arena (grown to hold
    every start, goal and obstacle) and moves at most ``s`` per step (``|v| T`` plus the
    disturbance bound; a gaussian disturbance counted at 12 standard deviations), so it stays
    in the arena grown by ``max_steps * s``; ``L`` is the diagonal of that box, and
    ``[x_lo, x_hi] x [y_lo, y_hi]`` the box (:class:`swarm_env.task.ObservationBounds`).

    ## Global state

    ``state()`` returns ``Box(low, high, (6 N,), float32)`` (``state_space``), the input of
    a centralised critic (MAPPO); robot ``i`` holds entries ``6i .. 6i + 5``, world frame:

    {state_table}

    The controllers read ``env.poses`` instead: the ``(N, 3)`` float64 poses ``(x, y,
    theta)`` (world frame, headings wrapped to ``[-pi, pi)`` after every step).

    ## Rewards

    Per robot and step, with ``d`` its distance to the goal, ``parked = d <= goal_tolerance``
    and ``a_1 T`` the largest displacement of one step (0.017 m for the thesis robot):

    | term | value | default weight |
    |---|---|---|
    | progress | ``progress_weight * (d_prev - d) / (a_1 T)`` (about +1 per step at full speed towards the goal) | 1.0 |
    | parking | ``+park_bonus`` on entering the tolerance, ``-park_bonus`` on leaving it | 10.0 |
    | time | ``-time_penalty`` for every step not parked | 0.01 |
    | collision | ``-collision_penalty`` for every step in collision (robot or obstacle) | 20.0 |
    | clearance | ``-clearance_weight * (1 - min(max(c, 0), m) / m)`` every step, ``m = clearance_margin`` | 0.0 (off) |

    Progress and parking are differences of a potential (``-d / (a_1 T)`` and ``parked``), so
    wandering back and forth, in and out of the tolerance, earns nothing; the time penalty
    makes the team want to finish early, which the termination when all are parked rewards
    (no reward is left to farm after it). The collision penalty exceeds the time penalty of a
    whole episode, so ending an episode by colliding never pays.

    The clearance term (off by default, ``clearance_margin`` 0.1 m) shapes the approach to
    contact: ``c`` is the robot's smallest clearance to another robot or an obstacle at the
    sampling instant (the one it observes), parked or not; the cost is zero from
    ``clearance_margin`` on, rises linearly to ``clearance_weight`` at contact and stays there
    in an overlap. With ``clearance_weight = 0`` it is not computed: the reward is the same bits.

    ## Starting state

    Every robot at the scenario's ``start`` pose (deterministic); ``reset(seed=...)`` only
    seeds the disturbance generator ``self.np_random``.

    ## Episode end

    Checked after every step, for the whole team (no robot leaves ``agents`` mid-episode):

    - terminated when every robot is parked at the same step;
    - terminated at the first collision (true geometry, along the arcs of eq. (8) between
      the sampling instants, SPEC sections 3 and 14) when ``collision="terminate"``
      (default); ``"continue"`` lets robots overlap (no contact physics) and keeps penalising each step in collision;
    - truncated after ``max_steps`` steps (default ``scenario.max_steps``; 1500 for thesis).

    After the end ``agents`` is empty; call ``reset()``. ``infos[agent]`` is
    ``{{"pose": (3,), "goal": (2,), "distance": float, "parked": bool, "collided": bool}}``,
    the arrays fresh and writable at every step. With ``action_mask=True`` it also holds
    ``"action_mask"``: ``int8`` of length ``M``, 1 for the motions whose one-step worst-case
    position stays safe against the obstacles and against every neighbour's one-step
    reachable set (:mod:`swarm_env.masks`), for PettingZoo's ``TerminateIllegalWrapper``,
    TorchRL's ``use_mask=True`` and MaskablePPO. Robots drawing from their masks at the same
    time never collide, with no coordination, under no or bounded multiplicative disturbance
    (spinning is then always allowed); under additive noise a robot with no safe motion may
    spin anyway and nothing is guaranteed for that step.

    ## Arguments

    ``swarm_env.parking_v0.parallel_env(scenario="thesis", render_mode=None, **overrides)``:

    - ``scenario``: built-in name, TOML path, ``"random:N=6,obstacles=3,seed=4"`` or a
      :class:`~swarm_env.scenario.Scenario`.
    - ``render_mode``: ``None``, ``"rgb_array"`` (``render()`` returns an ``(H, W, 3)`` uint8
      frame) or ``"human"`` (a matplotlib window; off-screen with a warning when headless).
      ``render(mode)`` (RLlib's call) ignores ``mode``: the mode is fixed at construction.
    - ``max_steps`` (alias ``max_cycles``, PettingZoo's name; not both), ``dt``,
      ``goal_tolerance``: override the scenario's values.
    - ``disturbance`` (a kind ``"none" | "multiplicative" | "additive"``, a dict or a
      :class:`~swarm_env.dynamics.Disturbance`), ``distribution`` (``"bounded" |
      "gaussian"``), ``magnitude``, ``heading``: override the scenario's disturbance.
    - ``collision``: ``"terminate"`` (default) or ``"continue"``.
    - ``n_neighbors`` (3), ``n_obstacles_observed`` (3): observation slots.
    - ``progress_weight`` (1.0), ``park_bonus`` (10.0), ``time_penalty`` (0.01),
      ``collision_penalty`` (20.0), ``clearance_weight`` (0.0): reward weights;
      ``clearance_margin`` (0.1 m, ``> 0``): where the clearance term starts.
    - ``action_mask`` (``False``): add the action masks to the infos.

    Every value is validated like a scenario file; an unknown argument or a bad value raises
    ``ValueError`` naming it.
    """

    metadata = {"name": "parking_v0", "render_modes": list(RENDER_MODES), "render_fps": 10, "is_parallelizable": True}

    def __init__(self, scenario: str | Scenario = "thesis", render_mode: str | None = None, **overrides: Any) -> None:
        """Build the env; see the class docstring for the arguments.

        Raises:
            ValueError: an unknown argument, a bad value or render mode, naming it.
        """
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode: expected None or one of {RENDER_MODES}, got {render_mode!r}")
        resolved, settings = resolve(scenario, "parallel_env", overrides)
        self._sim = BatchedParking(resolved, 1, autoreset=False, **asdict(settings))
        self.scenario = resolved
        self.settings = settings
        self.render_mode = render_mode
        n = resolved.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._agent_set = frozenset(self.possible_agents)
        self._indexed_agents = tuple(enumerate(self.possible_agents))
        self._n_motions = resolved.robot.n_motions
        self._action_space = spaces.Discrete(self._n_motions)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._action_space)
        self._build_spaces()
        self._goals = resolved.goals.copy()
        self._motions: dict[tuple[int, ...], Motions] = {}
        self._trail: list[np.ndarray] = []
        self._canvas: Any = None
        self._window: Any = None

    # -- copies ---------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """The env's state for a copy (copy.deepcopy, pickle), without what a copy rebuilds or cannot share.

        The simulator copies itself (:class:`~swarm_env.batched.BatchedParking` rebinds its
        views); the cache of prepared motions is refilled on use, and the drawing surfaces
        (a figure, a window) are made anew by the copy's first :meth:`render`.
        """
        state = self.__dict__.copy()
        state["_motions"], state["_canvas"], state["_window"] = {}, None, None
        return state

    # -- spaces ---------------------------------------------------------------------------
    def _build_spaces(self) -> None:
        """Observation and state spaces; their bounds depend on ``max_steps`` (see the docstring)."""
        self._observation_space = observation_space(self.scenario, self.settings)
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._observation_space)
        self.state_space = state_space(self.scenario)

    @property
    def observation_bounds(self) -> ObservationBounds:
        """The box the robots stay in, from which the observation and state bounds come."""
        return ObservationBounds.of(self.scenario)

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of ``agent`` (the same object on every call)."""
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        """The action space of ``agent`` (the same object on every call)."""
        self._check_agent(agent)
        return self._action_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._agent_set:
            raise ValueError(f"agent: unknown agent {agent!r}; agents are robot_0 .. robot_{len(self._goals) - 1}")

    # -- settings -------------------------------------------------------------------------
    @property
    def max_steps(self) -> int:
        """Truncation horizon in steps."""
        return self._sim.max_steps

    @max_steps.setter
    def max_steps(self, value: int) -> None:
        self._sim.max_steps = value
        self.scenario = self._sim.scenario
        self._build_spaces()

    @property
    def max_cycles(self) -> int:
        """PettingZoo's name of :attr:`max_steps` (``parallel_api_test`` sets it)."""
        return self.max_steps

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.max_steps = value

    @property
    def np_random(self) -> np.random.Generator:
        """The generator of every disturbance draw, seeded by :meth:`reset`."""
        return self._sim.generators[0]

    # -- API --------------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Put every robot at its start; ``seed`` seeds :attr:`np_random` (``None`` continues it).

        ``options`` is accepted for API compatibility and not used.
        """
        obs, info = self._sim.reset(seed=seed)
        self.agents = self.possible_agents[:]
        poses = info["pose"][0]
        if self.render_mode is not None:
            self._trail = [poses]
        infos = self._infos(poses, info)
        if self.render_mode == "human":
            self.render()
        return dict(zip(self.agents, obs[0], strict=True)), infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply one motion per robot.

        Args:
            actions: ``{agent: motion index}`` for every agent in :attr:`agents`.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)``, dicts keyed by agent.

        Raises:
            ValueError: a missing, unknown or invalid action, or a step after the episode ended.
        """
        agents = self.agents
        if not agents:
            raise ValueError("step: the episode has ended (or reset() was never called); call reset() first")
        if not isinstance(actions, dict) or actions.keys() != self._agent_set:
            self._reject(actions)
        motions = [actions[a] for a in agents]
        n_motions = self._n_motions
        for motion in motions:
            # Plain ints in range pass here; anything else (numpy integers, 0-d arrays, and
            # the errors, bool included) goes through _coerce.
            if type(motion) is not int or not 0 <= motion < n_motions:
                motions = self._coerce(actions)
                break
        key = tuple(motions)  # plain ints by now: bools and floats were refused above
        prepared = self._motions.get(key)
        if prepared is None:
            prepared = self._sim.motions(np.array([motions], dtype=np.int64))
            for array in prepared:
                array.setflags(write=False)
            if len(self._motions) < MOTION_CACHE:
                self._motions[key] = prepared
        obs, rewards, terminated, truncated, info = self._sim.step_motions(prepared)
        poses = info["pose"][0]
        done_t, done_tr = bool(terminated[0]), bool(truncated[0])
        # Not strict: the lengths are equal by construction, and a strict zip over an array
        # costs a microsecond more (the check at the end raises StopIteration in numpy).
        result = (
            dict(zip(agents, obs[0], strict=False)),
            dict(zip(agents, rewards.tolist()[0], strict=False)),
            dict.fromkeys(agents, done_t),
            dict.fromkeys(agents, done_tr),
            self._infos(poses, info),
        )
        if done_t or done_tr:
            self.agents = []
        if self.render_mode is not None:
            self._trail.append(poses)
            if self.render_mode == "human":
                self.render()
        return result

    def _infos(self, poses: np.ndarray, info: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
        goals = self._goals.copy()  # fresh rows: writable, and a caller's edit stays its own
        distance, parked = info["distance"].tolist()[0], info["parked"].tolist()[0]
        collided = info["collided"].tolist()[0]
        # Row views by index and plain lists: cheaper than zipping six iterables per step.
        infos = {
            agent: {
                "pose": poses[i],
                "goal": goals[i],
                "distance": distance[i],
                "parked": parked[i],
                "collided": collided[i],
            }  # fmt: skip
            for i, agent in self._indexed_agents
        }
        if "action_mask" in info:
            for agent, mask in zip(self.possible_agents, info["action_mask"][0], strict=False):
                infos[agent]["action_mask"] = mask
        return infos

    def _reject(self, actions: Any) -> None:
        """Raise the ``ValueError`` describing why ``actions`` is not a valid action dict."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions: expected a dict {{agent: motion}}, got {type(actions).__name__} {actions!r}")
        unknown = sorted(set(actions) - self._agent_set, key=str)
        if unknown:
            raise ValueError(f"actions: unknown agent {unknown[0]!r} (value {actions[unknown[0]]!r})")
        missing = [a for a in self.agents if a not in actions]
        raise ValueError(f"actions: missing action for agent {missing[0]!r}; every live agent needs one")

    def _coerce(self, actions: dict[str, Any]) -> list[int]:
        """Motion indices from ``actions``, accepting 0-d integer arrays; raises on anything else."""
        motions = []
        for agent in self.agents:
            value = actions[agent]
            if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iu":
                value = value.item()
            if isinstance(value, bool) or not isinstance(value, _INTEGER_TYPES):
                raise ValueError(
                    f"actions[{agent!r}]: expected an integer motion index, got {type(value).__name__} {value!r}"
                )
            if not 0 <= value < self._n_motions:
                raise ValueError(f"actions[{agent!r}]: motion {value!r} is not in [0, {self._n_motions})")
            motions.append(int(value))
        return motions

    def state(self) -> np.ndarray:
        """Global state ``(6 N,)`` float32 inside :attr:`state_space` (layout in the class docstring)."""
        return self._sim.task.state(self._sim.poses)[0]

    @property
    def poses(self) -> np.ndarray:
        """``(N, 3)`` float64 copy of the poses ``(x, y, theta)``, the controllers' input."""
        return self._sim.poses[0].copy()

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Draw the scene: an ``(H, W, 3)`` uint8 frame (``rgb_array``), a window (``human``), or nothing.

        Args:
            mode: ignored (RLlib passes one); the mode is the ``render_mode`` of the constructor.
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from swarm_env import render as drawing

        poses = self._sim.poses[0]
        kwargs = {"trails": np.array(self._trail) if len(self._trail) > 1 else None, "title": self._title()}
        if self.render_mode == "rgb_array":
            if self._canvas is None:
                self._canvas = drawing.FrameCanvas()
            return self._canvas.frame(self.scenario, poses, **kwargs)
        if self._window is None:
            self._window = drawing.HumanWindow(fps=self.metadata["render_fps"])
        self._window.show(self.scenario, poses, **kwargs)
        return None

    def _title(self) -> str:
        step = int(self._sim.episode_steps[0])
        parked = int(self._sim.measurements.parked[0].sum())
        return f"{self.scenario.name}: step {step}, {parked}/{len(self._goals)} parked"

    def close(self) -> None:
        """Close the render window and free the off-screen figure."""
        if self._window is not None:
            self._window.close()
            self._window = None
        self._canvas = None


# The documentation page's tables come from the field tuples of swarm_env.task, the same
# description the observation and its bounds are built from.
ParkingEnv.__doc__ = ParkingEnv.__doc__.format(
    observation_table=observation_table().replace("\n", "\n    "), state_table=state_table().replace("\n", "\n    ")
)


def parallel_env(scenario: str | Scenario = "thesis", render_mode: str | None = None, **overrides: Any) -> ParkingEnv:
    """The parking task as a PettingZoo ParallelEnv (arguments in :class:`ParkingEnv`)."""
    return ParkingEnv(scenario, render_mode=render_mode, **overrides)


def raw_env(scenario: str | Scenario = "thesis", render_mode: str | None = None, **overrides: Any) -> AECEnv:
    """The parking task as an AEC env, unwrapped (PettingZoo's ``raw_env``)."""
    return parallel_to_aec_wrapper(parallel_env(scenario, render_mode=render_mode, **overrides))


def env(scenario: str | Scenario = "thesis", render_mode: str | None = None, **overrides: Any) -> AECEnv:
    """The parking task as an AEC env with PettingZoo's usual wrappers (bounds check, call order)."""
    aec = raw_env(scenario, render_mode=render_mode, **overrides)
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(aec))
