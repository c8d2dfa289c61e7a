"""Settings of the switching MPCs (SPEC 5.1-5.3): ``[controllers.nominal|robust|stochastic]`` and CLI flags.

Frozen dataclasses checked once in ``__post_init__``; each field's docstring is its help text.
:class:`SwitchingSettings` holds what every controller on the switching engine shares (the
barrier certificates, the shield and the distributed MPC extend it too).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from baselines.strategies import QUANTILES
from swarm_env.validation import check_bool, check_choice, check_int, check_number, check_per_motion, check_probability

#: Longest prediction horizon a setting accepts (steps): far beyond any useful look-ahead (the
#: MPCs enumerate M^(N_p / b) sequences per robot; the shield checks H steps per proposal).
MAX_HORIZON = 1000
#: Stage costs the robust MPC can run with (:class:`RobustSettings`).
ROBUST_COSTS = ("worst_case", "nominal")
#: Default :attr:`SwitchingSettings.node_limit`. Measured with no budget binding: the most nodes
#: any step took over the thesis experiments (the 701 episodes of nominal, robust, stochastic and
#: cbf in results/thesis, 485,261 steps) is 256, and over the scaling study's N = 12 layouts (20,
#: 600-step cap) 343; a step of the crowd scenario 4,073. 20,000 nodes take 0.6 to 2.5 s on a
#: core shared by three processes, well inside the ``time_limit`` guard, which so binds after it.
NODE_LIMIT = 20_000
#: Solvers of the coupled groups (:attr:`SwitchingSettings.solver`).
SOLVERS = ("enumeration", "milp")


@dataclass(frozen=True)
class SwitchingSettings:
    """Settings shared by the switching MPCs (``[controllers.nominal]`` and CLI flags)."""

    horizon: int = 8
    """Prediction horizon ``N_p`` (steps)."""
    faces: int = 8
    """Faces ``n`` of the polytope of eq. (10)."""
    blocking: int = 1
    """Move blocking ``b``: each motion is held for ``b`` steps (``M^ceil(N_p / b)`` sequences)."""
    prune: bool = True
    """Skip robot-obstacle and robot-robot pairs that cannot meet within the horizon (exact)."""
    terminal_cost: bool = False
    """Add ``terminal_weight * d_geo(p(N_p))^2``, the geodesic cost-to-go (our addition)."""
    terminal_weight: float = 2.0
    """Weight of the terminal cost (compare: the stage costs sum ``N_p`` squared distances)."""
    guide_inflation: float | None = None
    """Obstacle inflation of the geodesic guide (m); ``None``: ``R_rob`` plus the polytope corners."""
    node_limit: int = NODE_LIMIT
    """Budget of the search per step: nodes of the branch-and-bound (HiGHS' nodes with ``solver = "milp"``); when
    hit, the best plan found is returned with status "node_limit". A count, so an episode does not depend on the
    machine's load."""
    time_limit: float = 10.0
    """Wall-clock guard of the search per step (s), far above any step's need; when hit, the best plan found is
    returned with status "time_limit" (and the episode then depends on the machine's speed)."""
    solver: str = "enumeration"
    """Coupled-group solver: "enumeration" (exact branch-and-bound) or "milp" (the same program in cvxpy + HiGHS,
    where a user adds constraints: baselines.milp)."""

    def __post_init__(self) -> None:
        check_int("horizon", self.horizon, 1)
        if self.horizon > MAX_HORIZON:  # a longer look-ahead only spends memory and minutes
            raise ValueError(f"horizon: at most {MAX_HORIZON} steps, got {self.horizon}")
        check_int("faces", self.faces, 3)
        check_int("blocking", self.blocking, 1)
        if self.blocking > self.horizon:
            raise ValueError(f"blocking: must be <= horizon = {self.horizon}, got {self.blocking!r}")
        check_bool("prune", self.prune)
        check_bool("terminal_cost", self.terminal_cost)
        check_number("terminal_weight", self.terminal_weight)
        if self.guide_inflation is not None:
            check_number("guide_inflation", self.guide_inflation)
        check_int("node_limit", self.node_limit, 1)
        check_number("time_limit", self.time_limit, positive=True)
        check_choice("solver", self.solver, SOLVERS)


@dataclass(frozen=True)
class RobustSettings(SwitchingSettings):
    """Robust MPC settings (section 3.2)."""

    disturbance_bound: float | tuple[float, ...] | None = None
    """``D_M``: ``None`` from the scenario's disturbance; a number is the bound of the most displaced
    motion, spread as the disturbance kind says (scaled by ``|v_sigma| / a_1`` under multiplicative
    noise, the same for every motion under additive noise); a list gives one bound per motion."""
    cost: Literal["worst_case", "nominal"] = "worst_case"
    """Stage cost: ``"worst_case"`` (13), the seed's, or ``"nominal"`` (9) (the ablation's tightening only)."""
    tightening: bool = True
    """Tighten the constraints by ``R_t``, eq. (14); ``False``: untightened (10) (the ablation's cost only)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "disturbance_bound", check_per_motion("disturbance_bound", self.disturbance_bound))
        check_choice("cost", self.cost, ROBUST_COSTS)
        check_bool("tightening", self.tightening)


@dataclass(frozen=True)
class StochasticSettings(SwitchingSettings):
    """Stochastic MPC settings (section 3.3)."""

    epsilon: float = 0.1
    """Allowed violation probability of each chance constraint (17), in ``(0, 0.5)``."""
    quantile: str = "cantelli"
    """``"cantelli"`` (eq. 19, any distribution) or ``"gaussian"`` (normal quantile)."""
    initial_variance: float = 0.0
    """``Sigma(0)`` per axis (m^2)."""
    variance: float | tuple[float, ...] | None = None
    """``Sigma_D``: ``None`` from the scenario's disturbance; a number is the per-axis variance of
    the most displaced motion, spread as the disturbance kind says (scaled by ``(|v_sigma| / a_1)^2``
    under multiplicative noise, the same for every motion under additive noise); a list gives one
    value per motion."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability("epsilon", self.epsilon, below=0.5)
        check_choice("quantile", self.quantile, QUANTILES)
        check_number("initial_variance", self.initial_variance)
        object.__setattr__(self, "variance", check_per_motion("variance", self.variance))
