"""swarm-thesis, run as a user runs it (short episodes): files, intervals, verdicts, caps, resume."""

import gzip
import json
import subprocess
import sys

from baselines.experiments.thesis import BEYOND, EXPERIMENTS
from swarm_env.evaluation.stats import wilson_interval

SEEDS, LAYOUTS, CAP = 5, 5, 30


def _thesis(out, *extra):
    return subprocess.run(
        [sys.executable, "-m", "baselines.experiments.thesis", "--out", str(out), "--seeds", str(SEEDS)]
        + ["--layouts", str(LAYOUTS)]
        + ["--max-steps", str(CAP), "--quiet", *extra],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )


def test_swarm_thesis_writes_intervals_verdicts_and_resumes(tmp_path):
    out = tmp_path / "results"
    proc = _thesis(out)
    assert proc.returncode == 0, proc.stderr
    assert "warning" not in proc.stderr.lower()
    table = (out / "thesis.md").read_text()
    for exp in EXPERIMENTS + BEYOND:
        thesis = json.loads((out / f"{exp.key}.json").read_text())
        layouts = json.loads((out / f"{exp.key}_layouts.json").read_text())
        assert thesis["schema"] == "swarm-eval/1" and thesis["controller"] == exp.controller
        assert thesis["experiment"]["figure"] == exp.figure and thesis["experiment"]["max_steps"] == CAP
        assert thesis["summary"]["episodes"] == (SEEDS if exp.disturbed else 1)
        assert layouts["scenario"] == f"thesis_like:seed=0..{LAYOUTS - 1}"
        assert layouts["summary"]["episodes"] == LAYOUTS
        assert len({e["scenario"] for e in layouts["episodes"]}) == LAYOUTS
        for result in (thesis, layouts):
            s = result["summary"]
            assert s["success_ci95"] == wilson_interval(s["success_count"], s["episodes"])
            assert all(e["steps"] == CAP for e in result["episodes"])  # 30 steps park nobody
        assert (out / f"{exp.key}.png").stat().st_size > 10_000
        assert f"| {exp.figure or 'beyond'} | {exp.controller} |" in table and exp.seed_outcome in table
    # Nobody parks in 30 steps: success 0/1 has the interval [0, 79] % (undecided), 0/5 [0, 43] % (decided).
    # Thesis rows: nominal and tube undecided (n = 1), robust agrees, stochastic differs; layout rows
    # (n = 5): robust agrees, the other three differ.
    assert table.count("| undecided (") == 2
    assert table.count("| agrees |") == 2
    assert table.count("**differs**: ours does not reach the goals") == 4
    assert "0 % [0, 43] (n = 5)" in table and "0 % [0, 79] (n = 1)" in table
    assert table.count("| no claim to compare |") == 4  # cbf and distributed, thesis and layouts: beyond the seed
    assert f"Episodes capped at {CAP} steps" in table
    for text in ("D_p + D_d <= D_M", "D_p^2 <= D_M^2 - D_d^2", "squared worst-case cost", "a_1 := |v_1|"):
        assert text in table
    robust = json.loads((out / "robust.json").read_text())
    assert robust["disturbance"] == {
        "kind": "multiplicative",
        "distribution": "bounded",
        "magnitude": 0.4,
        "heading": 0.0,
    }
    stochastic = json.loads((out / "stochastic.json").read_text())
    assert stochastic["disturbance"]["distribution"] == "gaussian" and stochastic["settings"]["epsilon"] == 0.1
    # one line per episode, one gzip member each; --resume redoes none of them and rewrites no byte
    written = (out / "episodes.jsonl.gz").read_bytes()
    lines = gzip.decompress(written).decode().splitlines()
    assert len(lines) == 4 * (SEEDS + LAYOUTS) + 2 * (1 + LAYOUTS)  # four disturbed experiments, two not
    reports = {path.name: path.read_text() for path in out.glob("*.json")}
    again = _thesis(out, "--resume")
    assert again.returncode == 0, again.stderr
    assert (out / "episodes.jsonl.gz").read_bytes() == written
    assert {path.name: path.read_text() for path in out.glob("*.json")} == reports  # rebuilt from the lines alone
    runs = [json.loads(text) for text in (out / "runs.jsonl").read_text().splitlines()]
    assert [r["episodes_run"] for r in runs] == [len(lines), 0] and runs[1]["resumed"] == len(lines)


def test_swarm_thesis_rejects_bad_counts(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "baselines.experiments.thesis", "--out", str(tmp_path), "--seeds", "0"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "seeds: expected an integer >= 1, got 0" in proc.stderr
