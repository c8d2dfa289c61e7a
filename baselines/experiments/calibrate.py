"""``swarm-calibrate``: are the stochastic MPC's chance constraints (17)-(19) what they claim? (SPEC 9)

The closed-loop rate of polytope violations cannot test the chance constraints: almost every
robot-step is far from every constraint. Here each constraint is measured where it is made:

1. Closed-loop stochastic-MPC episodes (one set per ``epsilon``) give the states.
2. At each sampled state the controller's chosen plan (its switching sequences) is simulated
   ``samples`` times, open loop, under the scenario's disturbance (the simulator's own step).
3. Every chance constraint of the plan (robot-obstacle and robot-pair, each horizon step ``k``
   at which the prediction has a variance) is the face ``h_j* . p >= S_j*`` that the plan
   satisfies with the most room; its empirical violation probability is the share of samples
   below it. Cantelli's tightening must keep it under ``epsilon`` for any distribution; the
   Gaussian quantile under Gaussian noise should sit near ``epsilon`` where the constraint is
   active (its nominal slack beyond the tightening under ``active`` standard deviations): there
   the measured rate is compared with the Gaussian model's ``Phi(-(slack + tightening) / sigma)``.

Beside it, in closed loop: the share of robot-steps whose next true position violates a
first-step constraint, over all robot-steps and over those whose first-step constraint was active.

By default both quantiles run and each writes ``DIR/<quantile>.json`` (swarm-calibrate/1),
``DIR/<quantile>.md`` (the table) and ``DIR/<quantile>.png`` into ``DIR = results/calibration``
(``--out``); ``--json`` or ``--plot`` write one quantile's report to those files instead::

    swarm-calibrate                                   # the committed results/calibration
    swarm-calibrate --quantile gaussian --json cal.json --plot cal.png
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
from scipy.stats import norm

from baselines.experiments.calibrate_report import format_report, plot_report
from baselines.mpc import StochasticMPC
from swarm_env.dynamics import disturbed_step, draw_noise
from swarm_env.evaluation import flags
from swarm_env.evaluation.controller import APPLIED_STATUSES as APPLIED
from swarm_env.evaluation.controller import Plan
from swarm_env.evaluation.runner import run_episode
from swarm_env.geometry import face_normals
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_int, check_number, check_probability

SCHEMA = "swarm-calibrate/1"
EPSILONS = (0.01, 0.05, 0.1, 0.2, 0.3, 0.45)
Quantile = Literal["cantelli", "gaussian"]
QUANTILES: tuple[str, ...] = get_args(Quantile)
#: Where the committed results lie (relative to the repository root, where the command runs).
DEFAULT_OUT = Path("results/calibration")


@dataclass(frozen=True)
class CalibrationSettings:
    """Settings of ``swarm-calibrate`` (each field is a flag)."""

    scenario: str = "thesis"
    """Scenario: built-in name, TOML path or random:...; a scenario without disturbance gets the seed's
    multiplicative gaussian 0.4 (std D_M / 3)."""
    epsilon: tuple[float, ...] = EPSILONS
    """Allowed violation probabilities to calibrate, each in (0, 0.5)."""
    quantile: Quantile = "cantelli"
    """Tightening quantile of the stochastic MPC: Cantelli (eq. 19) or the Gaussian quantile."""
    samples: int = 2000
    """Open-loop Monte Carlo samples per sampled state."""
    states: int = 200
    """Closed-loop states sampled per epsilon (evenly over the episodes' steps)."""
    episodes: int = 2
    """Closed-loop episodes per epsilon that give the states (seeds 0, 1, ...)."""
    horizon: int = 8
    """Prediction horizon N_p of the stochastic MPC."""
    active: float = 0.5
    """A constraint is active when its nominal slack beyond the tightening is under this many std."""
    max_steps: int | None = None
    """Cap on the closed-loop episodes (default: the scenario's)."""
    seed: int = 0
    """Seed of the Monte Carlo samples."""
    json: str | None = None
    """Write the swarm-calibrate/1 JSON here."""
    plot: str | None = None
    """Draw the measured violation probabilities against epsilon here (PNG)."""

    def __post_init__(self) -> None:
        for eps in self.epsilon:
            check_probability("epsilon", eps, below=0.5)
        for name in ("samples", "states", "episodes", "horizon"):
            check_int(name, getattr(self, name), 1)
        check_int("seed", self.seed, 0)
        check_number("active", self.active, positive=True)
        if self.max_steps is not None:
            check_int("max_steps", self.max_steps, 1)


def _disturbed(scenario: Scenario) -> Scenario:
    if scenario.disturbance.kind == "none":
        return scenario.with_overrides(disturbance="multiplicative", distribution="gaussian", magnitude=0.4)
    return scenario


def _simulate(
    scenario: Scenario, poses: np.ndarray, motions: np.ndarray, samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Open-loop positions ``(K, N, N_p, 2)`` of the switching sequences ``motions`` ``(N, N_p)``, simulated."""
    robot, d = scenario.robot, scenario.disturbance
    current = np.broadcast_to(poses, (samples, *poses.shape)).copy()  # (K, N, 3)
    out = np.empty((samples, len(poses), motions.shape[1], 2))
    for k in range(motions.shape[1]):
        noise = draw_noise(rng, (samples, len(poses)), d.distribution)
        current = disturbed_step(current, robot.v[motions[:, k]], robot.omega[motions[:, k]], scenario.dt, d, noise)
        out[:, :, k] = current[..., :2]
    return out


@dataclass(frozen=True)
class ChanceConstraints:
    """The chance constraints of one plan, as faces: ``h . (p_a(k) - p_b(k)) >= S`` (``b = -1``: none).

    Attributes:
        a, b: robots (``b = -1`` for an obstacle constraint).
        step: horizon step ``k`` (1-based).
        normal: ``(C, 2)`` the face normal ``h_j*`` with the most room in the plan.
        bound: ``(C,)`` the face offset (obstacle: ``h . c + rho``; pair: ``2 R_rob``).
        tightening: ``(C,)`` the strategy's margin ``f(eps) sigma``.
        sigma: ``(C,)`` standard deviation of ``h . p`` (pairs: both robots').
        slack: ``(C,)`` nominal margin beyond the tightening (>= 0 in a feasible plan).
    """

    a: np.ndarray
    b: np.ndarray
    step: np.ndarray
    normal: np.ndarray
    bound: np.ndarray
    tightening: np.ndarray
    sigma: np.ndarray
    slack: np.ndarray

    def margins(self, positions: np.ndarray) -> np.ndarray:
        """``h . (p_a - p_b) - S`` for positions ``(..., N, N_p, 2)``; ``(..., C)``."""
        k = self.step - 1
        pa = positions[..., self.a, k, :]
        pb = np.where((self.b >= 0)[:, None], positions[..., np.maximum(self.b, 0), k, :], 0.0)
        return ((pa - pb) * self.normal).sum(-1) - self.bound

    def active(self, stds: float) -> np.ndarray:
        return self.slack <= stds * self.sigma


def plan_constraints(ctrl: StochasticMPC, plan: Plan) -> ChanceConstraints:
    """The chance constraints of ``ctrl``'s ``plan``: one face per (robot, obstacle or robot, step) with a variance."""
    sc = ctrl.scenario
    var = ctrl.problem.uncertainty[plan.info["sequence_index"]]  # (N, N_p), eq. (15)
    mu = plan.predicted[:, 1:, :2]  # (N, N_p, 2)
    normals = face_normals(ctrl.settings.faces)
    n, horizon = var.shape
    steps = np.arange(1, horizon + 1)
    a, b, k, bound, sigma2, tight = [], [], [], [], [], []
    for o in range(sc.n_obstacles):
        offsets = sc.obstacle_centers[o] @ normals.T + sc.obstacle_radii[o] + sc.robot.radius  # (n,)
        a.append(np.repeat(np.arange(n), horizon))
        b.append(np.full(n * horizon, -1))
        k.append(np.tile(steps, n))
        bound.append(offsets)
        sigma2.append(var.ravel())
        tight.append(ctrl.problem.margin.single(var).ravel())
    i, j = np.triu_indices(n, k=1)
    if len(i):
        a.append(np.repeat(i, horizon))
        b.append(np.repeat(j, horizon))
        k.append(np.tile(steps, len(i)))
        bound.append(np.zeros(len(normals)) + 2 * sc.robot.radius)
        sigma2.append((var[i] + var[j]).ravel())
        tight.append(ctrl.problem.margin.pair(var[i], var[j]).ravel())
    if not a:
        return _empty()
    a, b, k = np.concatenate(a), np.concatenate(b), np.concatenate(k)
    offsets = np.concatenate([np.broadcast_to(o, (len(s), len(normals))) for o, s in zip(bound, sigma2, strict=True)])
    sigma2, tight = np.concatenate(sigma2), np.concatenate(tight)
    rel = mu[a, k - 1] - np.where((b >= 0)[:, None], mu[np.maximum(b, 0), k - 1], 0.0)  # (C, 2)
    room = rel @ normals.T - offsets  # (C, n)
    face = room.argmax(axis=1)
    keep = sigma2 > 0  # a prediction without variance is deterministic, not a chance constraint
    rows = np.arange(len(face))
    return ChanceConstraints(
        a[keep], b[keep], k[keep], normals[face][keep], offsets[rows, face][keep], tight[keep],
        np.sqrt(sigma2[keep]), (room[rows, face] - tight)[keep],
    )  # fmt: skip


def _empty() -> ChanceConstraints:
    ints, reals = np.empty(0, dtype=np.int64), np.empty(0)
    return ChanceConstraints(ints, ints, ints, np.empty((0, 2)), reals, reals, reals, reals)


def _block(violated: np.ndarray, c: ChanceConstraints, stds: float) -> dict[str, Any]:
    """Counts and violation probabilities of a set of constraints (all, and the active ones)."""
    hot = c.active(stds)
    model = norm.cdf(-(c.slack[hot] + c.tightening[hot]) / c.sigma[hot])
    return {
        "constraints": int(len(violated)),
        "max_violation_probability": float(violated.max()) if len(violated) else None,
        "mean_violation_probability": float(violated.mean()) if len(violated) else None,
        "active_constraints": int(hot.sum()),
        "active_mean_violation_probability": float(violated[hot].mean()) if hot.any() else None,
        "active_gaussian_model_probability": float(model.mean()) if hot.any() else None,
    }


def _select(c: ChanceConstraints, keep: np.ndarray) -> ChanceConstraints:
    return ChanceConstraints(*(getattr(c, f)[keep] for f in ChanceConstraints.__dataclass_fields__))


def _concat(tables: list[ChanceConstraints]) -> ChanceConstraints:
    if not tables:
        return _empty()
    return ChanceConstraints(
        *(np.concatenate([getattr(t, f) for t in tables]) for f in ChanceConstraints.__dataclass_fields__)
    )


class _RecordingMPC(StochasticMPC):
    """The stochastic MPC keeping the plan of every step of its episode, so nothing is planned twice."""

    def reset(self) -> None:
        super().reset()
        self.history: list[Plan | None] = []

    def plan(self, poses: np.ndarray) -> Plan:
        self.history.append(None)  # a solve that raises keeps the history aligned with the steps
        self.history[-1] = super().plan(poses)
        return self.history[-1]


def _episode(ctrl: _RecordingMPC, seed: int, max_steps: int | None) -> tuple[np.ndarray, list[Plan | None]]:
    """A closed-loop episode's states ``(T, N, 3)`` and the plan chosen at each of them."""
    trajectory = run_episode(ctrl, ctrl.scenario, seed, max_steps=max_steps).trajectory
    return trajectory, list(ctrl.history)


def _open_loop(
    ctrl: StochasticMPC, states: np.ndarray, plans: list[Plan | None], samples: int, rng: np.random.Generator
) -> tuple[np.ndarray, ChanceConstraints]:
    """Empirical violation probability of every chance constraint of the ``plans`` made at ``states``."""
    probabilities, tables = [], []
    for poses, plan in zip(states, plans, strict=True):
        if plan is None or plan.status not in APPLIED:
            continue
        c = plan_constraints(ctrl, plan)
        drawn = _simulate(ctrl.scenario, poses, plan.motions, samples, rng)  # (K, N, N_p, 2)
        probabilities.append((c.margins(drawn) < 0).mean(axis=0))
        tables.append(c)
    return (np.concatenate(probabilities) if probabilities else np.empty(0)), _concat(tables)


def _closed_loop(ctrl: StochasticMPC, trajectory: np.ndarray, plans: list[Plan | None], stds: float) -> dict[str, int]:
    """First-step chance constraints along a closed-loop run: does the next true position violate one?"""
    counts = {"robot_steps": 0, "violations": 0, "active_robot_steps": 0, "active_violations": 0}
    for t, plan in enumerate(plans):
        if plan is None or plan.status not in APPLIED:
            continue
        c = plan_constraints(ctrl, plan)
        first = _select(c, c.step == 1)
        after = np.repeat(trajectory[t + 1][:, None, :2], ctrl.settings.horizon, axis=1)  # step 1 read at k = 1
        broken = first.margins(after) < 0
        hot = first.active(stds)
        for robot in range(len(trajectory[t])):
            mine = (first.a == robot) | (first.b == robot)
            if not mine.any():
                continue
            counts["robot_steps"] += 1
            counts["violations"] += int(broken[mine].any())
            if hot[mine].any():
                counts["active_robot_steps"] += 1
                counts["active_violations"] += int(broken[mine].any())
    return counts


def calibrate_epsilon(settings: CalibrationSettings, scenario: Scenario, epsilon: float) -> dict[str, Any]:
    """One entry of ``results``: the open-loop calibration and the closed-loop rates at ``epsilon``."""
    ctrl = _RecordingMPC(scenario, epsilon=epsilon, quantile=settings.quantile, horizon=settings.horizon)
    episodes = [_episode(ctrl, seed, settings.max_steps) for seed in range(settings.episodes)]
    states = np.concatenate([trajectory[:-1] for trajectory, _ in episodes])
    plans = [plan for _, history in episodes for plan in history]
    picks = np.unique(np.linspace(0, len(states) - 1, settings.states).round().astype(int))
    rng = np.random.default_rng([settings.seed, round(epsilon * 1e6)])
    violated, constraints = _open_loop(ctrl, states[picks], [plans[p] for p in picks], settings.samples, rng)
    by_step = [
        {
            "step": k,
            **_block(violated[constraints.step == k], _select(constraints, constraints.step == k), settings.active),
        }
        for k in range(1, settings.horizon + 1)
    ]
    closed = [_closed_loop(ctrl, trajectory, history, settings.active) for trajectory, history in episodes]
    return {
        "epsilon": epsilon,
        "quantile": settings.quantile,
        "samples": settings.samples,
        "states": len(picks),
        **_block(violated, constraints, settings.active),
        "by_step": by_step,
        "closed_loop": {key: sum(c[key] for c in closed) for key in closed[0]},
    }


def calibrate(settings: CalibrationSettings) -> dict[str, Any]:
    """The swarm-calibrate/1 report over every epsilon of ``settings``."""
    scenario = _disturbed(load_scenario(settings.scenario))
    d = scenario.disturbance
    return {
        "schema": SCHEMA,
        "scenario": scenario.name,
        "disturbance": {"kind": d.kind, "distribution": d.distribution, "magnitude": d.magnitude},
        "settings": {k: v for k, v in asdict(settings).items() if k not in ("json", "plot")},
        "results": [calibrate_epsilon(settings, scenario, eps) for eps in settings.epsilon],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="swarm-calibrate", description=__doc__.splitlines()[0], conflict_handler="resolve"
    )
    flags.add_dataclass_arguments(parser, CalibrationSettings)
    parser.add_argument(
        "--quantile",
        choices=QUANTILES,
        help="tightening quantile of the stochastic MPC: Cantelli (eq. 19) or the Gaussian quantile "
        "(default: both into --out; cantelli with --json or --plot)",
    )
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="folder of the per-quantile files (default: %(default)s)"
    )
    args = parser.parse_args(argv)
    to_files = args.json is not None or args.plot is not None
    quantiles = [args.quantile] if args.quantile else ["cantelli"] if to_files else list(QUANTILES)
    try:
        runs = [_settings(args, quantile) for quantile in quantiles]
        for settings in runs:
            report = calibrate(settings)
            table = format_report(report)
            if to_files:
                _write(report, table, settings.json, settings.plot, None)
            else:
                stem = args.out / settings.quantile
                _write(report, table, f"{stem}.json", f"{stem}.png", f"{stem}.md")
            print(table)
    except ValueError as err:
        print(f"swarm-calibrate: error: {err}", file=sys.stderr)
        return 2
    return 0


def _settings(args: argparse.Namespace, quantile: str) -> CalibrationSettings:
    """The settings of one quantile's run from the parsed flags."""
    return flags.dataclass_from_args(CalibrationSettings, argparse.Namespace(**{**vars(args), "quantile": quantile}))


def _write(report: dict[str, Any], table: str, json_path: str | None, plot: str | None, md: str | None) -> None:
    """The report's JSON, figure and table, each where a path is given."""
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(report, indent=2) + "\n")
    if plot is not None:
        plot_report(report, plot)
    if md is not None:
        Path(md).write_text(table + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
