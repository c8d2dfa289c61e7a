"""The tutorials "add a disturbance model" and "add a scenario generator", run as a third party would.

A throwaway package holds the two tutorial modules and declares exactly the entry-point lines
their docstrings show, one per plugin; it is installed the way importlib.metadata sees any
distribution (a ``*.dist-info`` folder with ``entry_points.txt`` on ``PYTHONPATH`` of a
subprocess), and ``swarm-eval`` runs the new kind on the new generator's layouts.
"""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

TUTORIALS = Path(__file__).resolve().parents[1] / "examples" / "tutorials"


def _entry_point(path: Path) -> tuple[str, str]:
    """The group header and the one entry-point line a tutorial's docstring shows."""
    text = path.read_text()
    group, line = re.search(r'(\[project\.entry-points\."[\w.]+"\])\n\s+(\w+ = "[\w.:]+")', text).groups()
    return group.removeprefix("[project.entry-points.").removesuffix("]").strip('"'), line.replace('"', "")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    lines = []
    for name in ("add_disturbance", "add_generator"):
        shutil.copy(TUTORIALS / f"{name}.py", root / f"{name}.py")
        group, line = _entry_point(TUTORIALS / f"{name}.py")
        lines.append(f"[{group}]\n{line}\n")
    info = root / "acme_tutorials-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-tutorials\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("\n".join(lines))
    return root


def _run(site, *args, module="swarm_env.evaluation.cli"):
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    command = [sys.executable, "-m", module, *args] if module else [sys.executable, *args]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=300, check=False)


def test_each_tutorial_shows_one_entry_point_and_runs_as_a_script():
    assert _entry_point(TUTORIALS / "add_disturbance.py") == (
        "swarm_env.disturbances",
        "side_slip = add_disturbance:SideSlip",
    )
    assert _entry_point(TUTORIALS / "add_generator.py") == ("swarm_env.generators", "ring = add_generator:RING")
    for name in ("add_disturbance", "add_generator"):
        proc = subprocess.run(
            [sys.executable, str(TUTORIALS / f"{name}.py")], capture_output=True, text=True, timeout=120, check=False
        )
        assert proc.returncode == 0, proc.stderr
    assert "ring:N=6,radius=1,seed=3" in proc.stdout


def test_swarm_eval_lists_the_new_kind(site):
    proc = _run(site, "--help")
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"--disturbance \{[^}]*side_slip", proc.stdout)


def test_swarm_eval_runs_the_new_kind_on_the_new_generators_layouts(site, tmp_path):
    def evaluate(out, *extra):
        proc = _run(
            site,
            *("--controller", "greedy", "--scenario", "ring:N=4,radius=0.8,seed=0..2", "--max-steps", "25"),
            *("--json", str(out), "--no-progress", *extra),
        )
        assert proc.returncode == 0, proc.stderr
        return json.loads(out.read_text())

    slipped = evaluate(tmp_path / "slip.json", "--disturbance", "side_slip", "--magnitude", "0.3")
    assert slipped["disturbance"]["kind"] == "side_slip" and slipped["disturbance"]["magnitude"] == 0.3
    assert [e["scenario"] for e in slipped["episodes"]] == [f"ring:N=4,radius=0.8,seed={s}" for s in range(3)]
    assert all(e["steps"] == 25 for e in slipped["episodes"])
    # the same episodes without the disturbance end elsewhere: the kind displaced the robots
    calm = evaluate(tmp_path / "calm.json", "--disturbance", "none")
    moved = [np.array(e["final_distance"]) for e in slipped["episodes"]]
    still = [np.array(e["final_distance"]) for e in calm["episodes"]]
    assert all(np.abs(a - b).max() > 1e-3 for a, b in zip(moved, still, strict=True))


def test_the_new_kind_and_generator_are_loaded_by_the_scenario_and_the_env(site):
    code = (
        "from swarm_env import parallel_env, load_scenario\n"
        "s = load_scenario('ring:N=6,seed=4').with_overrides(disturbance='side_slip', magnitude=0.1)\n"
        "assert type(s.disturbance.model).__name__ == 'SideSlip' and s.n_robots == 6\n"
        "env = parallel_env('ring:N=3', disturbance='side_slip', distribution='gaussian', magnitude=0.1)\n"
        "env.reset(seed=0)\n"
        "env.step({a: 0 for a in env.agents})\n"
        "print(env.scenario.name)\n"
    )
    proc = _run(site, "-c", code, module=None)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ring:N=3,radius=1,seed=0"


def test_a_bad_key_of_the_new_generator_is_named(site):
    proc = _run(site, "--controller", "greedy", "--scenario", "ring:N=4,obstacles=2", "--max-steps", "2")
    assert proc.returncode == 2
    assert "'obstacles=2': expected key=value with key in ['N', 'radius', 'seed']" in proc.stderr
