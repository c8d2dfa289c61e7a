"""swarm-calibrate: measured violation probabilities of the chance constraints (17)-(19)."""

import json
import math

import numpy as np
import pytest
from scipy.stats import norm

from baselines.experiments.calibrate import CalibrationSettings, calibrate, main, plan_constraints
from baselines.mpc import StochasticMPC
from swarm_env import load_scenario

SMALL = {"samples": 1500, "states": 40, "episodes": 1, "max_steps": 400}


def _se(p, n):
    return math.sqrt(max(p, 1e-3) * (1 - p) / n)


@pytest.mark.slow
def test_cantelli_stays_under_epsilon_and_the_rate_rises_with_it():
    report = calibrate(CalibrationSettings(epsilon=(0.05, 0.2, 0.45), quantile="cantelli", **SMALL))
    maxima = [r["max_violation_probability"] for r in report["results"]]
    for r in report["results"]:
        assert r["constraints"] > 500 and r["states"] == 40
        assert r["max_violation_probability"] <= r["epsilon"] + 3 * _se(r["epsilon"], r["samples"])
    assert maxima[0] < maxima[-1]


@pytest.mark.slow
def test_the_gaussian_quantile_sits_at_epsilon_where_the_model_says():
    settings = {**SMALL, "states": 150, "max_steps": 600}
    report = calibrate(CalibrationSettings(epsilon=(0.1, 0.3), quantile="gaussian", **settings))
    for r in report["results"]:
        # the Gaussian quantile is exact for these Gaussian errors: no face beyond epsilon
        assert r["max_violation_probability"] <= r["epsilon"] + 4 * _se(r["epsilon"], r["samples"])
        # active constraints: Monte Carlo of the simulator against Phi(-(slack + f sigma) / sigma)
        assert r["active_constraints"] >= 3
        gap = abs(r["active_mean_violation_probability"] - r["active_gaussian_model_probability"])
        assert gap <= 4 * _se(r["epsilon"], r["samples"] * r["active_constraints"])
        assert r["active_mean_violation_probability"] > r["epsilon"] / 4  # near epsilon, not far below


def test_constraint_faces_reproduce_the_plan_numbers():
    scenario = load_scenario("thesis").with_overrides(disturbance="multiplicative", distribution="gaussian")
    ctrl = StochasticMPC(scenario, epsilon=0.1, quantile="gaussian")
    poses = scenario.starts.copy()
    poses[0, :2] = scenario.obstacle_centers[1] + [0.0, -0.33]  # close below the second obstacle
    plan = ctrl.plan(poses)
    c = plan_constraints(ctrl, plan)
    nominal = c.margins(plan.predicted[None, :, 1:, :2])[0]
    np.testing.assert_allclose(nominal, c.slack + c.tightening, atol=1e-12)
    assert (c.slack >= -1e-12).all()  # the plan keeps every tightened constraint
    np.testing.assert_allclose(c.tightening, norm.ppf(0.9) * c.sigma, rtol=1e-12)
    assert set(np.unique(c.step)) <= set(range(1, 9)) and (c.sigma > 0).all()


def test_command_writes_the_schema(tmp_path, capsys):
    out = tmp_path / "cal.json"
    args = ["--epsilon", "0.2", "--samples", "200", "--states", "5", "--episodes", "1", "--max-steps", "60"]
    assert main([*args, "--json", str(out), "--plot", str(tmp_path / "cal.png")]) == 0
    assert (tmp_path / "cal.png").stat().st_size > 10_000
    report = json.loads(out.read_text())
    assert report["schema"] == "swarm-calibrate/1" and report["disturbance"]["distribution"] == "gaussian"
    (r,) = report["results"]
    assert {"epsilon", "quantile", "samples", "constraints", "max_violation_probability", "by_step"} <= set(r)
    assert [b["step"] for b in r["by_step"]] == list(range(1, 9))
    assert sum(b["constraints"] for b in r["by_step"]) == r["constraints"]
    assert "| 0.2 | cantelli |" in capsys.readouterr().out
    assert main(["--epsilon", "0.6"]) == 2
    assert "epsilon: expected a probability in (0, 0.5), got 0.6" in capsys.readouterr().err


def test_command_rebuilds_the_folder_with_both_quantiles(tmp_path, capsys):
    args = ["--epsilon", "0.2", "--samples", "100", "--states", "3", "--episodes", "1", "--max-steps", "40"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f"{q}.{ext}" for q in ("cantelli", "gaussian") for ext in ("json", "md", "png")
    ]
    for quantile in ("cantelli", "gaussian"):
        report = json.loads((tmp_path / f"{quantile}.json").read_text())
        assert report["settings"]["quantile"] == quantile and "out" not in report["settings"]
        assert (tmp_path / f"{quantile}.md").read_text().splitlines()[2].startswith(f"| 0.2 | {quantile} |")
    printed = capsys.readouterr().out
    assert "| 0.2 | cantelli |" in printed and "| 0.2 | gaussian |" in printed
