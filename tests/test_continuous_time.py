"""Clearance along the exact arcs of eq. (8) between sampling instants (swarm_env.swept) and its users.

The reference everywhere is a brute force written from eq. (8) alone: the pose after a
fraction ``tau`` of the step is ``dynamics.step`` over ``tau T``, plus ``tau`` times the
disturbance displacement, sampled densely; its least value less the Lipschitz remainder
(half a sample spacing times the relative speed) bounds the true minimum from below.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.shield import Shield
from swarm_env.batched import BatchedParking
from swarm_env.dynamics import step
from swarm_env.geometry import face_normals, min_clearances, obstacle_clearances
from swarm_env.masks import ActionMasker
from swarm_env.parking_v0 import parallel_env
from swarm_env.scenario import load_scenario
from swarm_env.scenario.model import scenario_from_dict
from swarm_env.swept import (
    Paths,
    StepMotion,
    chord_lower_bound,
    deviation_bounds,
    face_change_depth,
    path_bounds,
    swept_min_clearances,
    swept_minimum,
)
from swarm_env.task import Task, TaskSettings

R_ROB = 0.055
SAMPLES = 4001


def _brute(a: Paths, b: Paths, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Least distance of ``a - b`` over ``SAMPLES`` instants, and the Lipschitz remainder between them."""
    tau = np.linspace(0.0, 1.0, SAMPLES)
    positions = []
    for paths in (a, b):
        nominal = step(paths.start, paths.v, paths.omega, dt)[:, :2]
        drift = paths.end - nominal  # the disturbance displacement, linear in time
        moved = step(paths.start[:, None, :], paths.v[:, None], paths.omega[:, None], tau[None, :] * dt)[..., :2]
        positions.append(moved + tau[None, :, None] * drift[:, None, :])
    rel = positions[0] - positions[1]
    least = np.hypot(rel[..., 0], rel[..., 1]).min(axis=1)
    speed = (np.abs(a.v) + np.abs(b.v)) * dt + np.hypot(*(a.end - b.end - (a.start[:, :2] - b.start[:, :2])).T)
    return least, speed * 0.5 / (SAMPLES - 1)


def _random_paths(rng: np.random.Generator, count: int, dt: float, noise: float) -> Paths:
    start = np.column_stack([rng.uniform(-0.25, 0.25, (count, 2)), rng.uniform(-np.pi, np.pi, count)])
    v = rng.uniform(-0.2, 0.2, count) * (rng.random(count) > 0.15)
    omega = rng.uniform(-4.0, 4.0, count) * (rng.random(count) > 0.15)
    end = step(start, v, omega, dt)[:, :2] + rng.normal(0.0, noise, (count, 2)) * (rng.random(count) > 0.5)[:, None]
    return Paths(start, end, v, omega)


@pytest.mark.parametrize("dt", [0.1, 0.5, 1.0, 2.5])
def test_the_bound_is_never_above_the_true_minimum_and_tight_to_twice_the_deviations(dt: float) -> None:
    rng = np.random.default_rng(int(dt * 10))
    a, b = _random_paths(rng, 400, dt, 0.02 * dt), _random_paths(rng, 400, dt, 0.02 * dt)
    least, remainder = _brute(a, b, dt)
    bound = path_bounds(a, b, dt)
    heights = deviation_bounds(a.v, a.omega, dt)[1] + deviation_bounds(b.v, b.omega, dt)[1]
    assert np.all(bound <= least + 1e-12)
    # The true minimum is at most the chord's least distance plus the heights, the bound at
    # least that distance less them.
    assert np.all(least - remainder - bound <= 2.0 * heights + 1e-12)
    assert np.any(heights > 0) and np.any(least - bound > 0.5 * heights)  # the cases are not all trivial


@pytest.mark.parametrize("dt", [0.1, 1.0, 2.5])
def test_the_swept_minimum_is_the_true_minimum_to_its_tolerance(dt: float) -> None:
    rng = np.random.default_rng(7 + int(dt * 10))
    a, b = _random_paths(rng, 300, dt, 0.02 * dt), _random_paths(rng, 300, dt, 0.02 * dt)
    reach = np.full(300, 2 * R_ROB)
    least, remainder = _brute(a, b, dt)
    found = swept_minimum(a, b, reach, dt)
    assert np.all(found >= least - remainder - reach - 1e-12)  # a sample of the exact path: never below the truth
    assert np.all(found <= least - reach + 1e-9)


def test_the_worst_case_bound_holds_for_every_constant_error_within_the_growth() -> None:
    rng = np.random.default_rng(3)
    dt, count = 1.0, 200
    a, b = _random_paths(rng, count, dt, 0.0), _random_paths(rng, count, dt, 0.0)  # nominal ends
    growth = rng.uniform(0.0, 0.05, count)
    slope_a, height_a = deviation_bounds(a.v, a.omega, dt)
    slope_b, height_b = deviation_bounds(b.v, b.omega, dt)
    start = a.start[:, :2] - b.start[:, :2]
    bound = chord_lower_bound(start, a.end - b.end - start, growth, slope_a + slope_b, height_a + height_b)
    for _ in range(8):
        angle = rng.uniform(0, 2 * np.pi, count)
        error = (growth * np.sqrt(rng.random(count)))[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        least, _ = _brute(Paths(a.start, a.end + error, a.v, a.omega), b, dt)
        assert np.all(bound <= least + 1e-12)


def test_face_change_depth_against_random_segments_and_the_isosceles_cut() -> None:
    rng = np.random.default_rng(5)
    n, rho = 8, 2 * R_ROB
    normals = face_normals(n)
    for length in (0.034, 0.04, 0.06, 0.09):
        count = 200_000
        angle, radius = rng.uniform(0, 2 * np.pi, count), rng.uniform(rho, rho / np.cos(np.pi / n) + length, count)
        x0 = radius[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        phi = rng.uniform(0, 2 * np.pi, count)
        x1 = x0 + length * np.column_stack([np.cos(phi), np.sin(phi)])
        outside = ((x0 @ normals.T).max(axis=1) >= rho) & ((x1 @ normals.T).max(axis=1) >= rho)
        d = x1 - x0
        t = np.clip(-(x0 * d).sum(axis=1) / (d * d).sum(axis=1), 0.0, 1.0)
        closest = np.hypot(*(x0 + t[:, None] * d).T)[outside]
        assert rho - closest.min() <= face_change_depth(length, rho, n) + 1e-12
    # The isosceles cut of the corner at angle pi / 8, both ends on the faces: depth by hand.
    length = 0.09
    corner = rho / np.cos(np.pi / n) * np.array([np.cos(np.pi / n), np.sin(np.pi / n)])
    leg = length / (2 * np.cos(np.pi / n))  # along each face from the corner
    # From the corner along the face x = rho (downwards) and along the face of normal pi / 4 (up and left).
    ends = [
        corner + leg * np.array([0.0, -1.0]),
        corner + leg * np.array([np.cos(3 * np.pi / 4), np.sin(3 * np.pi / 4)]),
    ]
    assert all(np.isclose((e @ normals.T).max(), rho) for e in ends)
    middle = 0.5 * (ends[0] + ends[1])
    assert np.linalg.norm(ends[0] - ends[1]) == pytest.approx(length)
    assert rho - np.linalg.norm(middle) == pytest.approx(float(face_change_depth(length, rho, n)), abs=1e-12)
    # The thesis numbers: v_max 0.2 m/s, T 0.1 s, R_rob 0.055 m, 8 faces: a relative chord of 0.04 m cuts
    # 8.28 mm deep into the octagon, whose corner stands 9.06 mm beyond the disc: no collision.
    assert face_change_depth(0.04, rho, n) == 0.0
    assert 0.02 * np.tan(np.pi / 8) == pytest.approx(0.0082843, abs=1e-7)
    assert rho * (1 / np.cos(np.pi / 8) - 1) == pytest.approx(0.0090631, abs=1e-7)
    assert rho - np.sqrt(rho**2 - 0.04**2 / 4) == pytest.approx(0.0018335, abs=1e-7)  # the disc-only sagitta
    with pytest.raises(ValueError, match="length"):
        face_change_depth(0.2, rho, n)


def _tunnel(starts: list[list[float]], dt: float = 1.0, **extra):
    """Two thesis robots at ``starts`` with a step of ``dt``."""
    raw = {
        "name": "tunnel",
        "dt": dt,
        "max_steps": 10,
        "goal_tolerance": 0.05,
        "robot": {"radius": R_ROB, "wheel_base": 0.105, "wheel_radius": 0.016, "v_max": 0.2},
        "robots": [{"start": s, "goal": [1.0 + k, 1.0]} for k, s in enumerate(starts)],
        **extra,
    }
    raw["robot"]["motions"] = [[1.0, -1.0], [-0.7, -1.0]]
    return scenario_from_dict(raw)


# Face to face 0.2 m apart, both driving the backward arc for 1 s: 0.044 m clear at both ends,
# through each other in between.
TUNNEL = [[-0.1, 0.0, np.pi], [0.1, 0.0, 0.0]]


def _tunnel_step(scenario) -> tuple[StepMotion, np.ndarray]:
    v, omega = scenario.robot.v[[1, 1]], scenario.robot.omega[[1, 1]]
    return StepMotion(scenario.starts, v, omega), step(scenario.starts, v, omega, scenario.dt)[:, :2]


def test_the_tunnel_is_clear_at_both_instants_and_collides_in_between() -> None:
    scenario = _tunnel(TUNNEL)
    motion, end = _tunnel_step(scenario)
    none = np.zeros((0, 2)), np.zeros(0)
    assert min_clearances(scenario.starts[:, :2], *none, R_ROB)[0].min() >= 0
    assert min_clearances(end, *none, R_ROB)[0].min() == pytest.approx(0.0442, abs=1e-4)
    swept = swept_min_clearances(motion, end, scenario.dt, *none, R_ROB)[0]
    paths = Paths(scenario.starts, end, motion.v, motion.omega)
    least, _ = _brute(*[Paths(*(f[[k]] for f in paths)) for k in (0, 1)], scenario.dt)
    assert swept == pytest.approx(least[0] - 2 * R_ROB, abs=1e-6)
    assert swept.max() < -0.07


def test_the_task_counts_the_tunnel_as_a_collision_of_both_robots() -> None:
    scenario = _tunnel(TUNNEL)
    task = Task(scenario, TaskSettings(), 1)
    motion, end = _tunnel_step(scenario)
    poses = step(scenario.starts, motion.v, motion.omega, scenario.dt)[None]
    batch = StepMotion(motion.start[None], motion.v[None], motion.omega[None])
    assert not task.measure(poses).collided.any()  # the sampled test misses it
    assert task.measure(poses, batch).collided.all()
    # Spinning in place: nothing to add.
    spin = StepMotion(motion.start[None], np.zeros((1, 2)), scenario.robot.omega[[0, 0]][None])
    assert not task.measure(scenario.starts[None], spin).collided.any()


def test_the_task_adds_nothing_on_thesis_steps_at_the_seeds_sampling_time() -> None:
    scenario = load_scenario("thesis")
    task = Task(scenario, TaskSettings(), 64)
    rng = np.random.default_rng(0)
    poses = np.broadcast_to(scenario.starts, (64, 3, 3)).copy()
    v, omega = scenario.robot.v, scenario.robot.omega
    for _ in range(150):
        motions = rng.integers(0, 2, (64, 3))
        after = step(poses, v[motions], omega[motions], scenario.dt)
        sampled = task.measure(after).collided
        swept = task.measure(after, StepMotion(poses, v[motions], omega[motions])).collided
        assert np.array_equal(sampled, swept)
        poses = after


def test_swept_min_clearances_are_the_sampled_ones_unless_a_path_dips_between_the_instants() -> None:
    scenario = load_scenario("thesis")
    rng = np.random.default_rng(1)
    poses = scenario.starts.copy()
    v, omega = scenario.robot.v, scenario.robot.omega
    centers, radii = scenario.obstacle_centers, scenario.obstacle_radii
    dips = 0
    for _ in range(300):
        motions = rng.integers(0, 2, 3)
        after = step(poses, v[motions], omega[motions], scenario.dt)
        motion = StepMotion(poses, v[motions], omega[motions])
        swept = swept_min_clearances(motion, after[:, :2], scenario.dt, centers, radii, R_ROB)[1]
        sampled = min_clearances(after[:, :2], centers, radii, R_ROB)[1]
        # The brute force per robot and obstacle: the path's least clearance where it is below both ends.
        for i in range(3):
            own = Paths(*(f[[i, i]] for f in Paths(poses, after[:, :2], v[motions], omega[motions])))
            other = Paths(np.column_stack([centers, np.zeros(2)]), centers, np.zeros(2), np.zeros(2))
            least, remainder = _brute(own, other, scenario.dt)
            least = least - radii - R_ROB
            start_k = obstacle_clearances(poses[[i], :2], centers, radii, R_ROB)[0]
            end_k = obstacle_clearances(after[[i], :2], centers, radii, R_ROB)[0]
            dipped = least < np.minimum(start_k, end_k) - 1e-12
            expected = np.where(dipped, least, end_k).min()
            if expected == end_k.min():
                assert swept[i] == sampled[i]  # bit for bit
            else:
                dips += 1
                assert expected - remainder.max() - 1e-12 <= swept[i] <= expected + 1e-9
        poses = after
    assert dips > 0  # random motions pass obstacles sideways: the case is exercised


def test_the_shield_refuses_the_tunnel() -> None:
    scenario = _tunnel(TUNNEL)
    motions, status, info = Shield(scenario).shield(scenario.starts, np.array([1, 1]), None)
    assert status == "optimal" and info["swept_repair"]
    # Each robot alone driving through the other's place ends 0.044 m from it, inside the octagon:
    # both must spin, the fewest overrides that keep clear along the step.
    assert motions.tolist() == [0, 0]


def test_the_shield_passes_a_motion_clear_along_the_whole_step() -> None:
    scenario = _tunnel([[-0.3, 0.0, 0.0], [0.3, 0.0, np.pi]])  # driving apart
    motions, _, info = Shield(scenario).shield(scenario.starts, np.array([1, 1]), None)
    assert motions.tolist() == [1, 1] and "swept_repair" not in info


# Found by a search over two-robot layouts at T = 1 s: robot 1's backward arc ends clear of every
# position robot 0 can reach, but crosses robot 0's own backward arc in between.
CROSSING = [[0.0, 0.0, 2.282], [0.11, -0.076, -1.446]]


def test_the_masks_disallow_a_motion_that_crosses_a_neighbours_arc_between_samples() -> None:
    scenario = _tunnel(CROSSING)
    masker = ActionMasker(scenario)
    safe = masker.safe(scenario.starts[None])[0]
    assert not safe[1, 1]
    nxt = step(scenario.starts[:, None, :], scenario.robot.v, scenario.robot.omega, scenario.dt)[..., :2]
    # The sampled rule alone allows it: every end of robot 1's arc against every end of robot 0's.
    rel = nxt[1, 1][None] - np.concatenate([scenario.starts[[0], :2], nxt[0]])
    margins = (rel @ masker.normals.T).max(axis=-1) - masker.pair_rho
    assert np.all(margins >= 0)
    # And the paths do meet: both on their backward arcs.
    motion = StepMotion(scenario.starts, scenario.robot.v[[1, 1]], scenario.robot.omega[[1, 1]])
    end = step(scenario.starts, motion.v, motion.omega, scenario.dt)[:, :2]
    assert swept_min_clearances(motion, end, scenario.dt, np.zeros((0, 2)), np.zeros(0), R_ROB)[0].min() < -0.02


def test_octagon_constraints_at_both_instants_bound_the_dip_along_the_arcs_at_the_seeds_numbers() -> None:
    # Any wheel speeds within v_max = 0.2 m/s (d_iw = 0.105 m), T = 0.1 s, R_rob = 0.055 m, 8 faces:
    # a pair outside each other's octagon at both instants comes at most face_change_depth (0 for
    # the relative chord of at most 0.04 m) plus both arcs' deviations (0.24 mm each) inside 2 R_rob.
    rng = np.random.default_rng(11)
    dt, rho, count = 0.1, 2 * R_ROB, 20_000
    normals = face_normals(8)
    wheels = rng.uniform(-0.2, 0.2, (2, count, 2))
    v, omega = wheels.mean(axis=-1), (wheels[..., 1] - wheels[..., 0]) / 0.105
    heading = rng.uniform(-np.pi, np.pi, (2, count))
    angle, radius = rng.uniform(0, 2 * np.pi, count), rng.uniform(rho, rho / np.cos(np.pi / 8) + 0.04, count)
    start_b = np.column_stack([np.zeros((count, 2)), heading[1]])
    start_a = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), heading[0]])
    a = Paths(start_a, step(start_a, v[0], omega[0], dt)[:, :2], v[0], omega[0])
    b = Paths(start_b, step(start_b, v[1], omega[1], dt)[:, :2], v[1], omega[1])
    rel_start, rel_end = a.start[:, :2] - b.start[:, :2], a.end - b.end
    outside = ((rel_start @ normals.T).max(axis=1) >= rho) & ((rel_end @ normals.T).max(axis=1) >= rho)
    keep = np.flatnonzero(outside & (np.hypot(*rel_start.T) < rho + 0.03))
    a, b = (Paths(*(f[keep] for f in p)) for p in (a, b))
    least, remainder = _brute(a, b, dt)
    length = np.hypot(*((a.end - b.end) - (a.start[:, :2] - b.start[:, :2])).T)
    heights = deviation_bounds(a.v, a.omega, dt)[1] + deviation_bounds(b.v, b.omega, dt)[1]
    assert len(keep) > 1000 and length.max() <= 0.04 + 1e-12 and heights.max() <= 2 * 0.2**2 / 0.21 * dt**2 / 8
    assert np.all(face_change_depth(length, rho, 8) == 0.0)
    assert np.all(least - remainder >= rho - face_change_depth(length, rho, 8) - heights - 1e-12)


def test_an_arc_along_an_octagon_face_enters_the_disc_at_the_seeds_numbers() -> None:
    # The sampled constraints are not enough by themselves: robot a drives the thesis' backward arc
    # (v = -0.17 m/s, omega = -0.5714 rad/s) with both ends on face 0 of robot b's octagon
    # (x = 2 R_rob), the chord along the face around its tangent point; the arc bulges towards b by
    # its sagitta R (1 - cos(T omega / 2)) = 0.121 mm, more than the face stands off the disc there
    # (0.0085^2 / (2 rho) = 0.33 mm at the ends, 0 at the middle): the discs touch in between.
    dt, rho, v, omega = 0.1, 2 * R_ROB, -0.17, -0.5714
    start = np.array([[0.0, 0.0, 0.0]])
    end = step(start, np.array([v]), np.array([omega]), dt)[0]
    chord = end[:2] - start[0, :2]
    # Turn and shift the step so that its chord is vertical on x = rho, centred on y = 0.
    turn = np.pi / 2 - np.arctan2(chord[1], chord[0])
    heading = start[0, 2] + turn
    middle_arc = step(start, np.array([v]), np.array([omega]), dt / 2)[0, :2] - start[0, :2]
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    bulge = rotation @ middle_arc - rotation @ chord / 2
    sign = 1.0 if bulge[0] < 0 else -1.0  # mirror so that the arc bulges towards -x (robot b)
    if sign < 0:
        heading, omega_used = np.pi - heading, -omega
    else:
        omega_used = omega
    y0 = -np.hypot(*chord) / 2
    a_start = np.array([[rho + 1e-9, y0, heading]])
    a_end = step(a_start, np.array([v]), np.array([omega_used]), dt)[:, :2]
    a = Paths(a_start, a_end, np.array([v]), np.array([omega_used]))
    b_start = np.zeros((1, 3))
    b = Paths(b_start, b_start[:, :2].copy(), np.zeros(1), np.zeros(1))
    normals = face_normals(8)
    for point in (a_start[0, :2], a_end[0]):
        assert (normals @ point).max() >= rho  # outside the octagon at both instants
    assert abs(a_end[0, 0] - a_start[0, 0]) < 1e-9  # the chord lies along face 0
    least, remainder = _brute(a, b, dt)
    height = deviation_bounds(a.v, a.omega, dt)[1][0]  # |v omega| T^2 / 8 = 0.121 mm
    assert least[0] + remainder[0] < rho - 0.9 * height  # the discs overlap by about the sagitta in between
    assert least[0] >= rho - height - 1e-12  # and by no more than the deviation bound


def test_the_env_counts_the_tunnel_and_the_sampled_clearances_miss_it() -> None:
    env = parallel_env(_tunnel(TUNNEL), collision="continue")
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step({agent: 1 for agent in env.agents})
    assert all(info["collided"] for info in infos.values())
    assert min_clearances(env.poses[:, :2], np.zeros((0, 2)), np.zeros(0), R_ROB)[0].min() > 0.04
    sim = BatchedParking(_tunnel(TUNNEL), 2)
    sim.reset(seed=0)
    _, _, _, _, batch = sim.step(np.array([[1, 1], [0, 0]]))
    assert batch["collided"].tolist() == [[True, True], [False, False]]
