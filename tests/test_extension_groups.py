"""The entry-point groups besides controllers: one loader (swarm_env.plugins) for every kind of plugin.

Each test installs a throwaway distribution (a ``*.dist-info`` folder with ``entry_points.txt``
and its module on ``sys.path``), re-reads the metadata, and removes it again afterwards.
"""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from swarm_env import load_scenario
from swarm_env.disturbances import DISTURBANCES
from swarm_env.dynamics import draw_noise
from swarm_env.noise import NOISE, distribution_names
from swarm_env.plugins import Plugins, instance_of
from swarm_env.scenario import builtin_scenarios, generator_names
from swarm_env.scenario.files import SCENARIOS
from swarm_env.scenario.names import GENERATORS

GROUPS = (DISTURBANCES, NOISE, SCENARIOS, GENERATORS)

MODULE = '''
import numpy as np

from swarm_env.noise import NoiseDistribution


class Corners(NoiseDistribution):
    """Unit noise on the four corners (+-1, +-1) / sqrt(2) and d3 in {-1, 1}: bounded, never inside."""

    def draw(self, rng, shape):
        signs = rng.integers(0, 2, shape + (3,)) * 2.0 - 1.0
        return signs * np.array([2**-0.5, 2**-0.5, 1.0])

    def variance(self, bound):
        return bound**2 / 2.0
'''

CORRIDOR = """
name = "corridor"
description = "Two robots passing in a corridor (a third-party scenario)."
dt = 0.1
max_steps = 200
goal_tolerance = 0.05

[robot]
radius = 0.055
wheel_base = 0.105
wheel_radius = 0.02
v_max = 0.2
motions = [[1.0, -1.0], [-0.7, -1.0]]

[[robots]]
start = [-1.0, 0.0, 0.0]
goal = [1.0, 0.0]

[[robots]]
start = [1.0, 0.2, 3.14159]
goal = [-1.0, 0.2]
"""


@pytest.fixture
def acme(tmp_path, monkeypatch):
    """A package ``acme_ext``: a noise distribution, a scenario file, and a few broken entry points."""
    package = tmp_path / "acme_ext"
    package.mkdir()
    (package / "__init__.py").write_text(MODULE)
    (package / "corridor.toml").write_text(CORRIDOR)
    (tmp_path / "acme_boom.py").write_text("raise RuntimeError('imported')\n")
    info = tmp_path / "acme_ext-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-ext\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        textwrap.dedent(
            """
            [swarm_env.distributions]
            corners = acme_ext:Corners
            boom = acme_boom:Anything

            [swarm_env.scenarios]
            corridor = acme_ext:corridor.toml
            nowhere = acme_ext:missing.toml

            [swarm_env.generators]
            absent = acme_absent.module:GENERATOR
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    for group in GROUPS:
        group.refresh()
    yield tmp_path
    monkeypatch.undo()
    for group in GROUPS:
        group.refresh()


def test_names_come_from_the_metadata_without_importing_anything(acme):
    assert distribution_names() == ("boom", "bounded", "corners", "gaussian")
    assert "acme_boom" not in sys.modules
    with pytest.raises(RuntimeError, match="imported"):  # used, the module is imported
        NOISE.load("boom")


def test_a_third_party_noise_distribution_drives_the_simulator(acme):
    noise = draw_noise(np.random.default_rng(0), (5, 2), "corners")
    assert noise.shape == (5, 2, 3)
    np.testing.assert_allclose(np.abs(noise), np.broadcast_to([2**-0.5, 2**-0.5, 1.0], (5, 2, 3)))
    scenario = load_scenario("thesis").with_overrides(disturbance="additive", distribution="corners", magnitude=0.05)
    # its variance reaches the controllers through the record: D_d^2 / 2 with D_d = 0.05 * 0.1
    np.testing.assert_allclose(scenario.disturbance.variance(scenario.robot.v, scenario.dt), [0.005**2 / 2] * 2)


def test_a_third_party_scenario_file_is_built_in(acme):
    assert "corridor" in builtin_scenarios()
    scenario = load_scenario("corridor")
    assert scenario.n_robots == 2 and scenario.source.endswith("corridor.toml")
    with pytest.raises(
        ValueError, match=r"scenario: entry point 'nowhere' = 'acme_ext:missing.toml' is not a scenario"
    ):
        load_scenario("nowhere")


def test_a_plugin_whose_package_is_missing_names_it(acme):
    assert "absent" in generator_names()
    with pytest.raises(ValueError, match="generator: 'absent' needs 'acme_absent', which is not installed; install"):
        load_scenario("absent:seed=1")


def test_an_unknown_name_lists_the_known_ones():
    group = Plugins("swarm_env.disturbances", "disturbance.kind", "kind", instance_of(object), "anything")
    with pytest.raises(ValueError, match=r"disturbance.kind: unknown kind 'wind'; expected one of \['additive', "):
        group.load("wind")
    with pytest.raises(ValueError, match=r"unknown kind \['wind'\]"):
        group.load(["wind"])
    with pytest.raises(ValueError, match=r"disturbance.distribution: unknown distribution 'cauchy'"):
        NOISE.load("cauchy")
    with pytest.raises(ValueError, match=r"not a built-in name, not a file, and not a generator name; expected a "):
        load_scenario("corridor")


def test_benchmark_tasks_are_the_built_in_scenarios_of_every_installed_package(acme):
    pytest.importorskip("benchmarl")
    code = "from swarm_env.benchmarl import ParkingTask; print(ParkingTask.CORRIDOR.default_config()['scenario'])"
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(acme)},
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "corridor"
