"""swarm-rl-comparison: the sweeps as swarm-eval runs them, resumed by episode, the report from the lines alone."""

import json
import shutil
from pathlib import Path

import pytest

from swarm_env.evaluation.sweep import read_lines
from train.comparison import CONDITIONS, folder_lines, identity, main, mappo_sweeps, sweeps

ROOT = Path(__file__).resolve().parent.parent
RL, MAPPO = ROOT / "results" / "rl", ROOT / "results" / "mappo"


def test_an_episode_is_named_by_its_controller_not_by_the_path_of_its_model():
    def line(controller, seed=0, wrapper=None):
        base = {"controller": controller, "scenario": "thesis", "seed": seed, "settings": {}, "overrides": {}}
        return {**base, "max_steps": None, "wrapper": wrapper}

    same = identity(line("ppo:results/rl/model.zip"))
    assert identity(line("ppo:elsewhere/model.zip")) == same
    for other in (line("maskable-ppo:results/rl/model.zip"), line("ppo:a", seed=1), line("ppo:a", wrapper="shield")):
        assert identity(other) != same


def test_every_committed_episode_counts_as_run():
    have = {identity(line) for lines in folder_lines(RL / "comparison").values() for line in lines}
    tasks = [task for sweep in sweeps() for task in sweep.tasks(None)]
    assert len(tasks) == 2000 and {identity(vars(task)) for task in tasks} == have
    for sweep, lines, _ in mappo_sweeps("results/mappo/policy.pt"):
        stored = {identity(line) for line in read_lines(MAPPO / f"{lines}.jsonl.gz")}
        assert {identity(vars(task)) for task in sweep.tasks(None)} == stored


def test_the_committed_report_is_rebuilt_from_its_lines(tmp_path, capsys):
    shutil.copytree(RL / "comparison", tmp_path / "comparison")
    assert main(["--out", str(tmp_path), "--report-only"]) == 0
    assert (tmp_path / "COMPARISON.md").read_bytes() == (RL / "COMPARISON.md").read_bytes()
    assert "| thesis, multiplicative bounded 0.4 | maskable-ppo | 96 % [90, 98] (n = 100)" in capsys.readouterr().out


def test_the_committed_mappo_reports_are_rebuilt_from_their_lines(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    from train.comparison import evaluate_mappo

    for path in MAPPO.glob("*.jsonl.gz"):
        shutil.copy(path, tmp_path)
    monkeypatch.chdir(ROOT)
    written = evaluate_mappo("results/mappo/policy.pt", tmp_path, quiet=True)
    assert [p.name for p in written] == ["thesis.json", "thesis_mult.json", "heldout.json", "thesis_sampled.json"]
    for path in written:
        assert json.loads(path.read_text()) == json.loads((MAPPO / path.name).read_text())


def test_a_small_comparison_runs_and_then_resumes_without_running(tmp_path):
    args = ["--out", str(tmp_path), "--conditions", "thesis", "--controllers", "greedy,random"]
    args += ["--max-steps", "5", "--workers", "1", "--quiet"]
    assert main(args) == 0
    lines = read_lines(tmp_path / "comparison" / "thesis.jsonl.gz")
    assert sorted({(line["controller"], line["wrapper"]) for line in lines}) == [("greedy", None), ("random", "shield")]
    assert len(lines) == 2 * len(CONDITIONS["thesis"].seeds) and all(line["steps"] == 5 for line in lines)
    report = (tmp_path / "COMPARISON.md").read_text()
    assert "| thesis, no disturbance | greedy |" in report and "| thesis, no disturbance | random + shield |" in report
    written = (tmp_path / "comparison" / "thesis.jsonl.gz").read_bytes()
    assert main(args) == 0
    assert (tmp_path / "comparison" / "thesis.jsonl.gz").read_bytes() == written


def test_an_unknown_condition_is_refused(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--conditions", "thesis,moon", "--report-only"])
    assert stop.value.code == 2 and "--conditions: unknown ['moon']" in capsys.readouterr().err
