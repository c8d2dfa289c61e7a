"""Controllers as plugins: a package that declares one entry point runs through swarm-eval unchanged.

The throwaway package is installed the way importlib.metadata sees any installed
distribution: a ``*.dist-info`` folder with ``entry_points.txt`` on ``sys.path`` (here through
``PYTHONPATH`` of a subprocess, so this test's own process and the venv stay untouched).
"""

import ast
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from swarm_env import load_scenario
from swarm_env.evaluation.registry import controller_class, controller_names, make_controller, split_name

PLUGIN = '''
"""A third-party controller: always spins, except that robot 0 drives when ``drive`` is set."""

from dataclasses import dataclass

import numpy as np

from swarm_env.evaluation import Controller, Plan
from swarm_env.evaluation.controller import build_settings


@dataclass(frozen=True)
class SpinSettings:
    drive: bool = False
    """Let robot 0 apply motion 1 (default: everyone spins)."""
    gain: float = 1.0
    """A number that only shows up in the JSON."""

    def __post_init__(self):
        if not self.gain > 0:
            raise ValueError(f"gain: must be > 0, got {self.gain!r}")


class SpinController(Controller):
    name = "spin"
    settings_class = SpinSettings

    def __init__(self, scenario, **settings):
        super().__init__(scenario)
        self.settings = build_settings(SpinSettings, self.name, self.scenario, settings)

    def plan(self, poses):
        motions = np.zeros((len(poses), 1), dtype=np.int64)
        motions[0, 0] = int(self.settings.drive)
        return Plan(motions, 0.0, "optimal")
'''


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    (root / "acme_spin.py").write_text(PLUGIN)
    info = root / "acme_spin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-spin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[swarm_env.controllers]\nspin = acme_spin:SpinController\n")
    return root


def _swarm_eval(site, *args, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "swarm_env.evaluation.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
        check=False,
    )


def test_a_plugin_is_listed_in_help_with_the_flags_of_its_settings(site):
    proc = _swarm_eval(site, "--help")
    assert proc.returncode == 0, proc.stderr
    assert "spin" in proc.stdout.split("registered controllers")[1]
    assert "--drive, --no-drive" in proc.stdout
    assert "Let robot 0 apply motion 1" in proc.stdout and "(default: spin: off)" in proc.stdout


def test_a_plugin_runs_through_swarm_eval_with_its_settings(site, tmp_path):
    out = tmp_path / "spin.json"
    proc = _swarm_eval(site, "--controller", "spin", "--drive", "--gain", "2.5", "--max-steps", "7", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert result["controller"] == "spin" and result["settings"] == {"drive": True, "gain": 2.5}
    assert result["episodes"][0]["steps"] == 7
    # robot 0 drove (motion 1 translates), the others only spun: their distance to the goal is unchanged
    scenario = load_scenario("thesis")
    start_distance = np.linalg.norm(scenario.starts[:, :2] - scenario.goals, axis=1)
    final = np.array(result["episodes"][0]["final_distance"])
    np.testing.assert_allclose(final[1:], start_distance[1:], atol=1e-4)
    assert abs(final[0] - start_distance[0]) > 0.05


def test_a_plugin_table_in_a_scenario_file_validates(site, tmp_path):
    thesis = load_thesis_toml()
    good = tmp_path / "good.toml"
    good.write_text(thesis + "\n[controllers.spin]\ngain = 3.0\n")
    bad = tmp_path / "bad.toml"
    bad.write_text(thesis + "\n[controllers.spin]\ngian = 3.0\n")
    out = tmp_path / "good.json"
    proc = _swarm_eval(site, "--controller", "spin", "--scenario", str(good), "--max-steps", "2", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())["settings"]["gain"] == 3.0
    proc = _swarm_eval(site, "--controller", "spin", "--scenario", str(bad), "--max-steps", "2")
    assert proc.returncode == 2
    assert "spin: unknown setting 'gian'; expected one of ['drive', 'gain']" in proc.stderr
    # without the plugin installed, the file still loads (the scenario module knows no controller),
    # and the same table is an unknown controller section where a controller is built from it
    load = f"import swarm_env; scenario = swarm_env.load_scenario({str(good)!r})"
    build = load + "; import swarm_env.evaluation as e; e.make_controller('greedy', scenario)"
    plain = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
        for code in (load, build)
    ]
    assert plain[0].returncode == 0, plain[0].stderr
    assert plain[1].returncode != 0 and "controllers.spin: unknown key" in plain[1].stderr


def load_thesis_toml():
    from importlib import resources

    return resources.files("swarm_env").joinpath("scenarios/thesis.toml").read_text()


def test_our_controllers_are_entry_points_and_names_take_arguments():
    assert {"nominal", "robust", "stochastic", "tube", "greedy", "ppo"} <= set(controller_names())
    assert split_name("ppo:runs/a:b/model.zip") == ("ppo", "runs/a:b/model.zip")
    assert split_name("nominal") == ("nominal", None)
    assert controller_class("greedy").argument is None and controller_class("ppo").argument == "model"
    with pytest.raises(ValueError, match="'greedy' takes no argument"):
        make_controller("greedy:x", "thesis")
    with pytest.raises(ValueError, match="'ppo' needs its model, as 'ppo:MODEL'"):
        make_controller("ppo:", "thesis")
    with pytest.raises(ValueError, match=r"unknown controller 'lqr'; expected one of \["):
        make_controller("lqr", "thesis")


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


@pytest.mark.parametrize(("package", "forbidden"), [("swarm_env", {"baselines", "train"}), ("baselines", {"train"})])
def test_the_import_graph_points_down_only(package, forbidden):
    root = Path(__file__).resolve().parents[1] / package
    edges = {(str(p.relative_to(root.parent)), m) for p in root.rglob("*.py") for m in _imports(p) if m in forbidden}
    assert not edges


def test_the_evaluation_harness_imports_no_controller_package():
    code = textwrap.dedent(
        """
        import sys
        import swarm_env, swarm_env.evaluation, swarm_env.evaluation.cli, swarm_env.evaluation.plots
        print(sorted(m for m in sys.modules if m.split('.')[0] in ('baselines', 'train')))
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


BLOCK_TORCH = """
import sys
class Refuse:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "stable_baselines3", "sb3_contrib"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Refuse())
from swarm_env.evaluation.cli import main
raise SystemExit(main(["--controller", "ppo:results/rl/model.zip", "--max-steps", "2", "--no-progress"]))
"""


def test_ppo_without_the_rl_extra_is_one_line_naming_the_extra():
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", BLOCK_TORCH], capture_output=True, text=True, cwd=root, check=False)
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert "'ppo' needs 'torch', which is not installed" in line and "pip install -e '.[rl]'" in line
