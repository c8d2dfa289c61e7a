"""The tutorial "add a controller", run as a third party would: installed by its entry-point lines, run by swarm-eval.

A throwaway package holds ``examples/tutorials/add_controller.py`` and declares exactly the
entry-point lines its docstring shows; it is installed the way importlib.metadata sees any
distribution (a ``*.dist-info`` folder with ``entry_points.txt`` on ``PYTHONPATH`` of a
subprocess), so this process and the venv stay untouched.
"""

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines.mpc import NominalMPC
from swarm_env import load_scenario
from swarm_env.geometry import face_normals, polytope_margin

TUTORIAL = Path(__file__).resolve().parents[1] / "examples" / "tutorials" / "add_controller.py"


def _entry_points() -> tuple[str, list[str]]:
    """The group and the entry-point lines the tutorial's docstring shows."""
    text = TUTORIAL.read_text()
    group, block = re.search(r'\[project\.entry-points\."([\w.]+)"\]\n((?:\s+[\w-]+ = "[\w.:]+"\n)+)', text).groups()
    return group, [line.strip().replace('"', "") for line in block.splitlines()]


@pytest.fixture(scope="module")
def tutorial():
    spec = importlib.util.spec_from_file_location("add_controller", TUTORIAL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    shutil.copy(TUTORIAL, root / TUTORIAL.name)
    group, lines = _entry_points()
    info = root / "acme_controllers-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-controllers\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n" + "\n".join(lines) + "\n")
    return root


def _swarm_eval(site, *args):
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    command = [sys.executable, "-m", "swarm_env.evaluation.cli", *args, "--no-progress"]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=300, check=False)


def test_the_docstring_shows_one_line_per_controller_and_the_file_runs_as_a_script():
    assert _entry_points() == (
        "swarm_env.controllers",
        ["goal-seeker = add_controller:GoalSeeker", "cautious = add_controller:CautiousMPC"],
    )
    proc = subprocess.run([sys.executable, str(TUTORIAL)], capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("goal-seeker: final distances") and "moving" in lines[0]
    assert lines[1].startswith("cautious: final distances")


def test_goal_seeker_takes_the_motion_that_ends_nearest_the_goal(tutorial):
    scenario = load_scenario("thesis")
    poses = scenario.starts.copy()
    poses[1, :2] = scenario.goals[1]  # parked: spins
    away = scenario.goals[0] - poses[0, :2]
    poses[0, 2] = np.arctan2(away[1], away[0]) + np.pi  # facing away from the goal: the backward arc nears it
    plan = tutorial.GoalSeeker(scenario, lookahead=1).plan(poses)
    robot = scenario.robot
    for i in (0, 2):
        c, s = np.cos(poses[i, 2]), np.sin(poses[i, 2])
        ends = []
        for m in range(robot.n_motions):
            v, w = robot.v[m], robot.omega[m]
            # eq. (8) by hand: an arc of radius v / w, or a straight segment
            dx, dy = (np.sin(w * scenario.dt) / w, (1 - np.cos(w * scenario.dt)) / w) if w else (scenario.dt, 0.0)
            ends.append(poses[i, :2] + v * np.array([c * dx - s * dy, s * dx + c * dy]))
        expected = int(np.argmin([np.linalg.norm(e - scenario.goals[i]) for e in ends]))
        assert plan.motions[i, 0] == expected
    assert plan.motions[0, 0] == 1 and plan.motions[1, 0] == 0
    assert plan.info["metrics"]["moving_share"].value == np.count_nonzero(plan.motions)


def test_a_cautious_mpc_without_a_cushion_is_the_nominal_mpc_and_with_one_keeps_it(tutorial):
    scenario = load_scenario("thesis")
    nominal, plain = NominalMPC(scenario, time_limit=10.0), tutorial.CautiousMPC(scenario, cushion=0.0, time_limit=10.0)
    cautious = tutorial.CautiousMPC(scenario, cushion=0.05, time_limit=10.0)
    poses = careful = scenario.starts.copy()
    normals, rho = face_normals(8), scenario.robot.radius
    for _ in range(40):
        a, b = nominal.plan(poses), plain.plan(poses)
        np.testing.assert_array_equal(a.motions, b.motions)
        assert a.cost == b.cost
        c = cautious.plan(careful)
        assert c.status == "optimal"
        p = c.predicted[:, 1:, :2]  # (N, N_p, 2)
        for centre, radius in zip(scenario.obstacle_centers, scenario.obstacle_radii, strict=True):
            assert (polytope_margin(p, centre, radius + rho, normals) >= 0.05 - 1e-12).all()
        pair = polytope_margin(p[:, None], p[None, :], 2 * rho, normals)  # (N, N, N_p)
        assert (pair[~np.eye(len(p), dtype=bool)] >= 0.1 - 1e-12).all()
        poses, careful = a.predicted[:, 1], c.predicted[:, 1]


def test_swarm_eval_lists_both_with_their_flags(site):
    proc = _swarm_eval(site, "--help")
    assert proc.returncode == 0, proc.stderr
    assert {"goal-seeker", "cautious"} <= set(re.findall(r"[\w-]+", proc.stdout.split("registered controllers")[1]))
    assert "--lookahead" in proc.stdout and "Steps each motion is held" in proc.stdout
    assert "--cushion" in proc.stdout and "Extra clearance (m)" in proc.stdout


def test_swarm_eval_runs_them_with_their_settings_and_metrics(site, tmp_path):
    out = tmp_path / "seeker.json"
    proc = _swarm_eval(site, "--controller", "goal-seeker", "--lookahead", "5", "--max-steps", "20", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert result["controller"] == "goal-seeker" and result["settings"] == {"lookahead": 5}
    (record,) = result["episodes"]
    assert record["steps"] == 20 and 0.0 < record["moving_share"] <= 1.0
    # Nominal without disturbance passes within a millimetre of an obstacle of the thesis layout;
    # the cautious variant keeps its cushion, to the record's rounding.
    clearance = {}
    for name, extra in (("nominal", ()), ("cautious", ("--cushion", "0.05"))):
        out = tmp_path / f"{name}.json"
        args = ("--controller", name, *extra, "--time-limit", "10", "--max-steps", "400", "--json", str(out))
        proc = _swarm_eval(site, *args)
        assert proc.returncode == 0, proc.stderr
        (record,) = json.loads(out.read_text())["episodes"]
        assert record["fallbacks"] == 0
        clearance[name] = record["min_obstacle_clearance"]
    assert clearance["nominal"] < 0.01 and clearance["cautious"] >= 0.05 - 5e-5
