"""The distributed MPC's last check along the arcs (baselines.swept_check): no applied pair of arcs dips below zero.

The reference is a brute force written from eq. (8) alone: each robot's pose at the fraction
``tau`` of the step is ``dynamics.step`` over ``tau T``, sampled densely; its least clearance is a
value of the exact paths (a negative one is a collision), and less the Lipschitz remainder (half
a sample spacing times the relative speed) a bound from below.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.distributed import DistributedMPC
from baselines.swept_check import ArcCheck
from swarm_env.dynamics import step
from swarm_env.evaluation.runner import run_episode
from swarm_env.geometry import face_normals
from swarm_env.scenario import load_scenario, scenario_from_dict

THESIS = load_scenario("thesis")
ROBOT, DT = THESIS.robot, THESIS.dt
R_ROB = ROBOT.radius
ARC = 1  # the thesis' backward arc, v = -0.17 m/s, omega = -0.5714 rad/s; motion 0 spins on the spot
SAMPLES = 4001


def _scenario(poses: np.ndarray, goals: np.ndarray, obstacles: list[tuple[np.ndarray, float]]):
    raw = THESIS.to_dict()
    raw.update(
        name="arcs",
        arena=[-5.0, 5.0, -5.0, 5.0],
        robots=[{"start": p.tolist(), "goal": g.tolist()} for p, g in zip(poses, goals, strict=True)],
        obstacles=[{"center": c.tolist(), "radius": r} for c, r in obstacles],
    )
    return scenario_from_dict(raw)


def _brute(poses: np.ndarray, motions: np.ndarray, centers: np.ndarray, radii: np.ndarray):
    """Least sampled clearance of each robot pair ``(N, N)`` and robot-obstacle pair ``(N, K)``, and the remainders."""
    tau = np.linspace(0.0, 1.0, SAMPLES)
    v, omega = ROBOT.v[motions], ROBOT.omega[motions]
    path = step(poses[:, None, :], v[:, None], omega[:, None], tau[None, :] * DT)[..., :2]  # (N, S, 2)
    rel = path[:, None] - path[None, :]
    robots = np.hypot(rel[..., 0], rel[..., 1]).min(axis=-1) - 2 * R_ROB
    np.fill_diagonal(robots, np.inf)
    obs = path[:, None] - centers[None, :, None]
    obstacles = np.hypot(obs[..., 0], obs[..., 1]).min(axis=-1) - radii[None] - R_ROB
    spacing = 0.5 * DT / (SAMPLES - 1)
    speed = np.abs(v)
    return robots, obstacles, (speed[:, None] + speed[None]) * spacing, speed[:, None] * spacing


def _face_graze() -> tuple[np.ndarray, np.ndarray]:
    """Robot 0 drives the backward arc with both ends on a face of spinning robot 1's octagon; the arc bulges into it.

    The chord runs along the face around its tangent point (``2 R_rob`` from robot 1): the ends
    stand 0.33 mm outside the disc, the arc's middle its sagitta (0.12 mm) inside.
    """
    v, omega = ROBOT.v[ARC], ROBOT.omega[ARC]
    heading = np.pi / 2 - omega * DT / 2 - np.pi  # the chord turns by omega T / 2 from the heading; v < 0 reverses it
    start = np.array([[0.0, 0.0, heading]])
    chord = step(start, np.array([v]), np.array([omega]), DT)[0, :2]
    middle = step(start, np.array([v]), np.array([omega]), DT / 2)[0, :2]
    side = np.sign(middle[0] - chord[0] / 2)  # which way the arc bulges off its chord (along +-x)
    own = np.array([1.0, 1.0 - chord[1] / 2, heading])
    other = np.array([1.0 + side * (2 * R_ROB + 1e-9), 1.0, 0.0])
    return np.array([own, other]), chord


def test_an_arc_along_a_face_is_clear_at_both_instants_and_spun_by_the_check():
    poses, chord = _face_graze()
    motions = np.array([ARC, 0])
    ends = step(poses, ROBOT.v[motions], ROBOT.omega[motions], DT)[:, :2]
    normals = face_normals(8)
    for a, b in ((poses[0, :2], poses[1, :2]), (ends[0], ends[1])):
        assert (normals @ (a - b)).max() >= 2 * R_ROB  # outside the other's octagon: the instant check passes
    robots, _, _, _ = _brute(poses, motions, np.zeros((0, 2)), np.zeros(0))
    assert robots[0, 1] < -1e-4  # the sagitta, 0.121 mm, less the 1e-9 m of room at the tangent point
    check = ArcCheck(_scenario(poses, poses[:, :2], []))
    assert check.dipping(poses, motions, ends, np.array([0, 1])).tolist() == [0]  # the mover, whatever its rank
    assert check.dipping(poses, motions, ends, np.array([1, 0])).tolist() == [0]
    assert check.dipping(poses, np.array([0, 0]), poses[:, :2], np.array([0, 1])).tolist() == []


def test_spinning_a_robot_changes_its_arc_and_the_check_goes_again():
    # The face graze with robot 1 driving off, away from robot 0 (no dip between them), its arc grazing an
    # obstacle beyond: round 1 spins robot 1 (the obstacle); robot 0's arc then dips into robot 1 where it
    # stands: round 2 spins robot 0; round 3 finds nothing.
    poses, _ = _face_graze()
    away = np.sign(poses[1, 0] - poses[0, 0])
    chord = _offset(0.0, ARC, np.array([1.0]))[0]
    poses[1, 2] = np.arctan2(0.0, away) - np.arctan2(chord[1], chord[0])  # its chord points away from robot 0
    middle = _offset(poses[1, 2], ARC, np.array([0.499, 0.5, 0.501])) + poses[1, :2]
    normal = np.array([-(middle[2] - middle[0])[1], (middle[2] - middle[0])[0]])
    radius = 0.15
    centre = middle[1] + normal / np.linalg.norm(normal) * (radius + R_ROB - 5e-5)  # beside its arc's middle
    centers, radii = centre[None], np.array([radius])
    motions = np.array([ARC, ARC])
    assert _clear(poses, motions, centers, radii)
    robots, obstacles, _, _ = _brute(poses, motions, centers, radii)
    assert robots[0, 1] > 0 and obstacles[1, 0] < 0 and obstacles[0, 0] > 0
    check = ArcCheck(_scenario(poses, poses[:, :2], [(centre, radius)]))
    rounds, applied = [], motions.copy()
    for _ in range(3):
        ends = step(poses, ROBOT.v[applied], ROBOT.omega[applied], DT)[:, :2]
        rounds.append(check.dipping(poses, applied, ends, np.array([0, 1])).tolist())
        applied[rounds[-1]] = 0
    assert rounds == [[1], [0], []]


def test_the_controller_spins_the_robot_whose_arc_dips_and_applies_arcs_that_do_not():
    # Robot 0's goal lies ahead along its backward arc, robot 1 sits on its goal: the rounds plan the arc,
    # which keeps the octagon constraints at every instant; the last check spins it.
    poses, _ = _face_graze()
    ahead = step(poses[:1], ROBOT.v[[ARC]], ROBOT.omega[[ARC]], 3 * DT)[0, :2]
    goals = np.array([poses[0, :2] + 5 * (ahead - poses[0, :2]), poses[1, :2]])
    scenario = _scenario(poses, goals, [])
    plan = DistributedMPC(scenario).plan(scenario.starts)
    assert plan.info["spun"] == [0]
    motions = plan.motions[:, 0]
    robots, _, _, _ = _brute(scenario.starts, motions, np.zeros((0, 2)), np.zeros(0))
    assert robots[0, 1] >= 0.0


def _offset(heading: float, motion: int, tau: np.ndarray) -> np.ndarray:
    """``(len(tau), 2)``: where a robot at the origin with ``heading`` is after ``tau T`` of ``motion``."""
    pose = np.array([[0.0, 0.0, heading]])
    return step(pose, ROBOT.v[[motion]], ROBOT.omega[[motion]], tau * DT)[:, :2]


def _grazing_case(rng: np.random.Generator):
    """A chain of three robots and an obstacle, each 0 to 0.1 mm inside the reach of one before it, off the ends.

    The relative path ``r(tau)`` of the new entity and the one before it is placed with
    ``r(tau*) = (reach - delta) n``, ``n`` the path's unit normal at ``tau*`` (either side): it comes
    nearest near ``tau*`` and is farther at both ends where it bends little (the brute force
    decides). Each link takes the side away from the chain.
    """
    poses = np.zeros((3, 3))
    poses[:, 2] = rng.uniform(-np.pi, np.pi, 3)
    motions = np.r_[ARC, rng.integers(0, 2, 2)]
    tau = rng.uniform(0.3, 0.7) + np.array([-1e-4, 0.0, 1e-4])

    def link(j: int, heading: float, motion: int, reach: float, placed: int) -> np.ndarray:
        """Where the next centre goes (at ``heading``, driving ``motion``) to graze robot ``j``."""
        # Against j's own motion, or (two moving robots, half the time) against j spinning: a dip once j spins.
        other = int(motions[j]) if motion != ARC or rng.random() < 0.5 else 0
        relative = _offset(heading, motion, tau) - _offset(poses[j, 2], other, tau)
        tangent = relative[2] - relative[0]
        normal = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
        gap = reach - rng.uniform(0.0, 1e-4)
        candidates = [poses[j, :2] - relative[1] + side * gap * normal for side in (-1.0, 1.0)]
        others = [k for k in range(placed) if k != j]
        room = [min((np.hypot(*(c - poses[k, :2])) for k in others), default=0.0) for c in candidates]
        return candidates[int(np.argmax(room))]

    for k in (1, 2):
        j = k - 1 if ARC in (motions[k - 1], motions[k]) else 0  # two spinning robots cannot graze: robot 0 moves
        poses[k, :2] = link(j, poses[k, 2], int(motions[k]), 2 * R_ROB, k)
    radius = rng.uniform(0.05, 0.25)
    last = int(np.flatnonzero(motions == ARC)[-1])
    centre = link(last, 0.0, 0, radius + R_ROB, 3)
    return poses, motions, centre[None], np.array([radius])


def _clear(poses, motions, centers, radii) -> bool:
    """Every pair clear at both instants (the check's precondition)."""
    ends = step(poses, ROBOT.v[motions], ROBOT.omega[motions], DT)[:, :2]
    for p in (poses[:, :2], ends):
        gap = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) - 2 * R_ROB
        np.fill_diagonal(gap, np.inf)
        if gap.min() < 0 or (np.hypot(*(p[:, None] - centers[None]).transpose(2, 0, 1)) - radii - R_ROB).min() < 0:
            return False
    return True


def test_spinning_to_a_fixpoint_leaves_no_pair_of_arcs_below_zero_and_spins_only_robots_that_may_dip():
    rng = np.random.default_rng(19)
    cases = dipped = 0
    while cases < 100:
        poses, motions, centers, radii = _grazing_case(rng)
        if not _clear(poses, motions, centers, radii):
            continue
        cases += 1
        check = ArcCheck(_scenario(poses, poses[:, :2] + 1.0, list(zip(centers, radii, strict=True))))
        rank = rng.permutation(len(poses))
        robots, obstacles, remainder, obstacle_remainder = _brute(poses, motions, centers, radii)
        dipped += bool(robots.min() < 0 or obstacles.min() < 0)
        # The first round: each spun robot is in a pair that may dip, and spins by the rule.
        first = check.dipping(poses, motions, step(poses, ROBOT.v[motions], ROBOT.omega[motions], DT)[:, :2], rank)
        moving = motions == ARC
        for i in first.tolist():
            partners = np.flatnonzero(robots[i] - remainder[i] < 0)
            by_rule = [j for j in partners if not moving[j] or rank[i] > rank[j]]
            assert moving[i] and (by_rule or (obstacles[i] - obstacle_remainder[i] < 0).any())
        # The fixpoint: at most one round per robot, then no pair comes below zero along the applied arcs.
        applied = motions.copy()
        for _ in range(len(poses) + 1):
            ends = step(poses, ROBOT.v[applied], ROBOT.omega[applied], DT)[:, :2]
            spin = check.dipping(poses, applied, ends, rank)
            if not len(spin):
                break
            applied[spin] = 0
        assert not len(spin)
        robots, obstacles, _, _ = _brute(poses, applied, centers, radii)
        assert robots.min() >= -1e-9 and obstacles.min() >= -1e-9
    assert dipped > 90  # the cases graze: most dip before the check


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "settings"),
    [("random:N=24,obstacles=8,seed=125", {}), ("random:N=24,obstacles=8,seed=139", {"stall_steps": 0})],
)
def test_layouts_whose_arcs_dipped_between_the_instants_run_without_collision(name, settings):
    # 8/125: robots 2 and 6 at step 723, a robot's arc along the other's octagon face; 8/139 (the protocol
    # alone): a robot's arc and an obstacle. About 6 s and 8 s of 24 robots each on an idle core.
    scenario = load_scenario(name)
    record = run_episode(DistributedMPC(scenario, **settings), scenario, 0).record
    assert record["collisions"] == 0
    assert record["min_robot_clearance"] >= 0 and record["min_obstacle_clearance"] >= 0
