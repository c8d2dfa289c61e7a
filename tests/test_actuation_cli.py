"""``swarm-eval --actuation continuous``: the navground peers' continuous reference through the evaluator's sweep."""

import importlib.util
import json
from pathlib import Path

import pytest

from swarm_env.evaluation.cli import main as swarm_eval
from swarm_env.evaluation.sweep import read_lines

HAVE_NAVGROUND = importlib.util.find_spec("navground") is not None
pytestmark = pytest.mark.skipif(not HAVE_NAVGROUND, reason="navground missing: pip install -e '.[peers]'")
#: Wall-clock fields: the only ones two runs of one episode may differ in.
TIMING = {"solve_time_ms", "step_solve_ms"}
COMMITTED = Path(__file__).resolve().parents[1] / "results" / "peers" / "thesis_mult.jsonl.gz"


def _numbers(line):
    return {k: v for k, v in line.items() if k not in TIMING}


def test_a_continuous_episode_through_swarm_eval_is_the_line_swarm_peers_records(tmp_path, capsys):
    from baselines.experiments.peers import main as swarm_peers

    layout, cap = "random:N=3,obstacles=1,seed=4", "40"
    results = tmp_path / "eval.jsonl"
    args = ["--controller", "orca", "--actuation", "continuous", "--scenario", layout, "--max-steps", cap]
    assert swarm_eval([*args, "--results", str(results), "--workers", "1", "--no-progress"]) == 0
    assert "| orca (continuous) |" in capsys.readouterr().out
    peers = tmp_path / "peers"
    peer_args = ["--scenario", layout, "--controllers", "orca", "--actuations", "continuous", "--max-steps", cap]
    assert swarm_peers([*peer_args, "--out", str(peers), "--quiet"]) == 0
    (ours,), (theirs,) = read_lines(results), read_lines(peers / "custom0.jsonl.gz")
    assert ours["actuation"] == "continuous" and ours["steps"] == 40
    assert _numbers(ours) == _numbers(theirs)
    assert ours["key"] == theirs["key"] and ours["key"] != json.dumps(["orca", layout, 0, {}, {}, 40, None])


@pytest.mark.skipif(not COMMITTED.exists(), reason="results/peers not in this checkout")
def test_swarm_eval_reproduces_a_committed_continuous_line_under_disturbance(tmp_path):
    # The thesis layout under the bounded multiplicative disturbance, disturbance seed 3: the
    # same task as the committed line of swarm-peers, so the same key and, bit for bit, the same numbers.
    results = tmp_path / "eval.jsonl.gz"
    args = ["--controller", "hrvo", "--actuation", "continuous", "--scenario", "thesis", "--seeds", "3..3"]
    args += ["--disturbance", "multiplicative", "--distribution", "bounded", "--magnitude", "0.4"]
    assert swarm_eval([*args, "--results", str(results), "--no-progress", "--workers", "1"]) == 0
    (ours,) = read_lines(results)
    committed = {line["key"]: line for line in read_lines(COMMITTED)}
    assert _numbers(ours) == _numbers(committed[ours["key"]])


def test_both_actuations_share_a_results_file_and_resume(tmp_path, capsys):
    results = tmp_path / "both.jsonl"
    base = ["--controller", "hl", "--scenario", "random:N=2,obstacles=1,seed=0", "--seeds", "0..1"]
    base += ["--max-steps", "8", "--results", str(results), "--no-progress", "--workers", "2"]
    assert swarm_eval(base) == 0
    assert swarm_eval([*base, "--actuation", "continuous"]) == 0  # other keys than the snapped lines'
    lines = read_lines(results)
    assert [line.get("actuation") for line in lines].count("continuous") == 2 and len(lines) == 4
    assert swarm_eval([*base, "--actuation", "continuous"]) == 2  # its own lines there, no --resume: refused
    assert "--resume" in capsys.readouterr().err
    assert swarm_eval([*base, "--actuation", "continuous", "--resume", "--json", str(tmp_path / "r.json")]) == 0
    assert len(read_lines(results)) == 4  # nothing ran again
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["actuation"] == "continuous" and report["summary"]["episodes"] == 2


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--controller", "greedy"], "'greedy' has none"),
        (["--controller", "orca,nominal"], "'nominal' has none"),
        (["--controller", "orca", "--shield"], "leave out --shield"),
    ],
)
def test_continuous_refuses_what_it_cannot_run_in_one_line(tmp_path, capsys, extra, needle):
    results = tmp_path / "none.jsonl"
    assert swarm_eval([*extra, "--actuation", "continuous", "--results", str(results), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swarm-eval: error: actuation:") and needle in err and err.count("\n") == 1
    assert not results.exists()  # refused before any episode ran
