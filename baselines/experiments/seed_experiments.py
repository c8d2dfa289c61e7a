"""The seed's simulations as data: controller, disturbance, what the seed says happened, and our verdict.

:data:`EXPERIMENTS` are the seed's figures 3-6, :data:`BEYOND` the standard answers its
references give; :data:`DEPARTURES` are where every experiment's formulation departs from the
seed's. :func:`verdict` compares our outcome with the seed's claim. ``swarm-thesis``
(:mod:`baselines.experiments.thesis`) runs them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: The departures from the seed that every experiment shares, named in thesis.md.
DEPARTURES = (
    "**`a_1 := |v_1|`.** The seed uses `a_1` (the speed scale of `D_M = 0.4 T a_1` and of the tube's `D_p`) "
    "without defining it; we take the largest linear speed of a motion, `max_sigma |v_sigma|` (0.17 m/s here, so "
    "`0.4 T a_1` = 0.0068 m per step).",
    "**`R_t` grows only while moving (eq. 11, not the literal eq. 12).** Eq. (12) adds `D_M` at every step; we "
    "add the per-motion bound `D_M(sigma(k))`, zero for the spinning motion under the multiplicative model, as "
    "eq. (11) implies (a robot that spins on the spot is not displaced).",
    "**The squared worst-case cost.** Eq. (13) is implemented as `sum_k (|p(k) - goal| + R_t(k))^2`, the square "
    "of the worst-case distance over the error ball; the ablation (`results/ablation/ablation.md`) measures what it "
    "does.",
    "**`D_p + D_d <= D_M` in place of the seed's `D_p^2 <= D_M^2 - D_d^2`.** The reference step and the "
    "disturbance push together in arbitrary directions, so the bound of their sum is the Minkowski sum of the two "
    "discs; the seed's bound is not valid for arbitrary directions and equals ours when `D_d = 0` (SPEC 5.4).",
    "**Tube: face selection.** Each constraint of QP (26) uses one face of the polytope (10): the face of largest "
    "margin at the candidate plan (the previous plan shifted one step, or 'stay where you are' at the start and "
    "after a failed solve), so the problem is a convex QP and the candidate is always feasible.",
    "**Tube: offset relaxation.** Where the candidate itself is inside an inflated disc along the selected face "
    "(references start within `R_obs + R_rob + R_M` of an obstacle or `2 (R_rob + R_M)` of each other), that row "
    "asks only for `h . x >= min(S, h . x_candidate)`: the reference may not go deeper, and the row is the full "
    "constraint once the candidate clears it. This keeps the QP feasible at `t = 0`; the tube's collision "
    "guarantee holds from the moment the references are separated.",
    "**Tube: first-step clipping.** The first planned reference step is clipped to the disc `|Delta p_ref| <= D_p` "
    "(it lies in the inscribed polygon up to solver tolerance), so the bound `R_M` holds exactly.",
    "**Tube: geodesic carrot and yielding (our additions).** Cost (26) aims at a 'carrot' `1.5 N_p D_p` ahead on "
    "a shortest collision-free path around the inflated obstacles (a geodesic distance field on a 2.5 cm grid) "
    "instead of the goal itself: with the goal as target two references stall for good at the inflated obstacles "
    "(radius 0.15 + 0.055 + R_M), a local minimum of the convex QP. When two references pressed against each "
    "other have both moved less than `D_p` in 40 steps, one of them yields: it backs along its own reference "
    "history until it is clear of the other's geodesic path (the one whose way back stays farther from the "
    "other's way forward).",
    "**Our choices where the seed gives no number.** The thesis scenario's two obstacles are ours (the seed "
    "publishes none); the prediction horizon `N_p = 8` of the switching MPCs, the polytope's `n = 8` faces and "
    "the goal tolerance of 0.05 m (a robot is parked when `|p - goal| <= 0.05 m`) are ours too.",
    "**One disturbance draw per sampling step.** The disturbance of eqs. (5)-(7) is drawn once per step and held "
    "for the whole step: it perturbs the displacement of the step of eq. (8), not a continuous-time motion.",
    "**The chance constraint on the face with most room.** The polytope constraint (10) holds when a position is "
    "beyond at least one face; the stochastic MPC tightens that one test, `max_f h_f (p - c) >= rho + "
    "f(eps) sqrt(Sigma)`, so the probability bound of (17)-(19) is the one of the face with most room, not of "
    "each face.",
    "**Infeasible steps spin.** Where a controller finds no feasible plan (or its solver fails), every robot "
    "takes the spinning motion for that step, the safe motion of the multiplicative model; the step is counted "
    "as a fallback.",
)


@dataclass(frozen=True)
class Experiment:
    """One of the seed's simulations: controller, disturbance, and what the seed says happened."""

    key: str
    #: The seed's figure, or ``None`` for a baseline beyond the seed (its references [3], [5]).
    figure: int | None
    controller: str
    disturbance: dict[str, Any]
    settings: dict[str, Any]
    seed_outcome: str
    #: Does the seed say the robots reach their goals? (the claim we compare against; ``None``: no claim)
    seed_reaches_goals: bool | None
    #: Where our formulation departs from the seed's, and why (empty: none).
    our_changes: str = ""

    @property
    def disturbed(self) -> bool:
        """Whether episodes differ by seed (an undisturbed experiment is deterministic: one seed)."""
        return self.disturbance.get("disturbance", "none") != "none"


EXPERIMENTS = (
    Experiment("nominal", 3, "nominal", {"disturbance": "none"}, {}, "reaches the goals, no collision", True),
    Experiment(
        "robust",
        4,
        "robust",
        {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4},
        {},
        "too conservative: fails to reach the goals",
        False,
    ),
    Experiment(
        "stochastic",
        5,
        "stochastic",
        {"disturbance": "multiplicative", "distribution": "gaussian", "magnitude": 0.4},
        {"epsilon": 0.1},
        "reaches the goals",
        True,
    ),
    Experiment(
        "tube",
        6,
        "tube",
        {"disturbance": "none"},
        {},
        "reaches the goals, robots inside their tubes",
        True,
        "the geodesic carrot and the yielding rule, the face selection, offset relaxation and first-step "
        "clipping of the reference QP, and `D_p + D_d <= D_M` (see 'Departures from the seed').",
    ),
)
#: Beyond the seed: the standard answers its references give, under the disturbance of its fig. 4.
BEYOND = (
    Experiment(
        "cbf",
        None,
        "cbf",
        {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4},
        {},
        "not in the seed: barrier certificates, its ref. [5]",
        None,
    ),
    Experiment(
        "distributed",
        None,
        "distributed",
        {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4},
        {"strategy": "robust"},
        "not in the seed: distributed MPC, its ref. [3]",
        None,
    ),
)


def verdict(exp: Experiment, summary: dict[str, Any]) -> str:
    """Our outcome against the seed's, decided by the success rate's Wilson 95 % interval.

    The seed says the robots reach the goals (figs. 3, 5, 6) or that they do not (fig. 4). A
    claim of reaching agrees when the whole interval lies above 50 %, differs when it lies
    below, and is undecided when it contains 50 %; a claim of not reaching the reverse.
    Collisions, where any, are added to the verdict.
    """
    lo, hi = summary["success_ci95"]
    if exp.seed_reaches_goals is None:
        text = "no claim to compare"
        if summary["collision_count"]:
            text += f"; collisions in {summary['collision_count']}/{summary['episodes']}"
        return text
    if lo > 0.5:
        reached: bool | None = True
    elif hi < 0.5:
        reached = False
    else:
        reached = None
    if reached is None:
        text = "undecided (the interval contains 50 %)"
    elif reached == exp.seed_reaches_goals:
        text = "agrees"
    else:
        text = "**differs**: " + ("ours reaches the goals" if reached else "ours does not reach the goals")
    if summary["collision_count"]:
        text += f"; collisions in {summary['collision_count']}/{summary['episodes']}"
    return text
