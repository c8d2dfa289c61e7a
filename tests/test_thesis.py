"""swarm-thesis, run as a user runs it (short episodes): files, table, no warnings."""

import json
import subprocess
import sys

from baselines.thesis import EXPERIMENTS


def test_swarm_thesis_writes_table_json_and_figures(tmp_path):
    out = tmp_path / "results"
    proc = subprocess.run(
        [sys.executable, "-m", "baselines.thesis", "--out", str(out), "--seeds", "2", "--max-steps", "40"],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "warning" not in proc.stderr.lower()
    table = (out / "thesis.md").read_text()
    for exp in EXPERIMENTS:
        data = json.loads((out / f"{exp.key}.json").read_text())
        assert data["schema"] == "swarm-eval/1" and data["controller"] == exp.controller
        assert data["experiment"]["figure"] == exp.figure
        expected_seeds = 2 if data["disturbance"]["kind"] != "none" else 1
        assert data["summary"]["episodes"] == expected_seeds
        assert (out / f"{exp.key}.png").stat().st_size > 10_000
        assert f"| {exp.figure} | {exp.controller} |" in table and exp.seed_outcome in table
    # 40 steps park nobody: every row must say so against the seed's claim where it claims parking
    assert table.count("**differs**") == sum(e.seed_reaches_goals for e in EXPERIMENTS)
    robust = json.loads((out / "robust.json").read_text())
    assert robust["disturbance"] == {
        "kind": "multiplicative",
        "distribution": "bounded",
        "magnitude": 0.4,
        "heading": 0.0,
    }
    stochastic = json.loads((out / "stochastic.json").read_text())
    assert stochastic["disturbance"]["distribution"] == "gaussian" and stochastic["settings"]["epsilon"] == 0.1
