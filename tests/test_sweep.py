"""Sweeps: the same episodes whatever the backend and worker count, resumable, summarised with intervals."""

import gzip
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from swarm_env.evaluation.cli import main as swarm_eval
from swarm_env.evaluation.report import summarize
from swarm_env.evaluation.stats import bootstrap_median_interval, rates_differ, two_proportion_p_value, wilson_interval
from swarm_env.evaluation.sweep import EpisodeTask, LineWriter, grid, read_lines, run_sweep

DISTURBED = {"disturbance": "multiplicative", "distribution": "gaussian", "magnitude": 0.4}
TIMING_KEYS = {"solve_time_ms", "step_solve_ms"}


def _tasks(n_seeds=4, max_steps=25):
    scenarios = [("thesis", ["thesis"]), ("random:N=3,obstacles=1,seed=5..6", ["random:N=3,obstacles=1,seed=5"])]
    # default settings: the engine's budget is a node count, so machine load cannot change an outcome
    return grid(["greedy", "nominal"], scenarios, range(n_seeds), lambda _: {}, DISTURBED, max_steps)


def _outcomes(lines):
    return [{k: v for k, v in line.items() if k not in TIMING_KEYS} for line in lines]


def test_grid_is_controller_major_and_keys_identify_episodes():
    tasks = _tasks(n_seeds=2)
    assert [(t.controller, t.scenario, t.seed) for t in tasks[:3]] == [
        ("greedy", "thesis", 0),
        ("greedy", "thesis", 1),
        ("greedy", "random:N=3,obstacles=1,seed=5", 0),
    ]
    assert len({t.key for t in tasks}) == len(tasks) == 8
    relabelled = EpisodeTask("greedy", "thesis", "another label", 0, {}, DISTURBED, 25)
    assert relabelled.key == tasks[0].key  # the group is a label, not part of the episode


@pytest.mark.slow
def test_outcomes_do_not_depend_on_the_backend_or_the_worker_count():
    tasks = _tasks()
    serial = run_sweep(tasks, workers=1, show_progress=False)
    pooled = run_sweep(tasks, workers=2, show_progress=False)
    assert _outcomes(pooled) == _outcomes(serial)
    assert len({json.dumps(line["final_distance"]) for line in serial}) > 4  # seeds and layouts really differ
    pytest.importorskip("ray")
    on_ray = run_sweep(tasks, workers=2, backend="ray", show_progress=False)
    assert _outcomes(on_ray) == _outcomes(serial)


def test_results_are_appended_and_resumed_without_redoing_an_episode(tmp_path):
    results = tmp_path / "sweep.jsonl"
    tasks = _tasks(n_seeds=2, max_steps=10)
    first = run_sweep(tasks[:3], workers=1, results=results, show_progress=False)
    with pytest.raises(ValueError, match="already holds episodes of this sweep; pass --resume"):
        run_sweep(tasks, workers=1, results=results, show_progress=False)
    # a writer killed mid-line leaves a torn last line: resuming cuts it off and redoes that episode
    with results.open("a") as handle:
        handle.write('{"schema": "swarm-eval-episode/1", "key": "torn')
    lines = run_sweep(tasks, workers=1, results=results, resume=True, show_progress=False)
    stored = read_lines(results)
    assert [line["key"] for line in stored] == [t.key for t in tasks]
    assert lines[:3] == first
    assert _outcomes(lines) == _outcomes(run_sweep(tasks, workers=1, show_progress=False))


def test_gzip_results_append_one_member_per_line_and_resume_past_a_torn_member(tmp_path):
    results = tmp_path / "sweep.jsonl.gz"
    tasks = _tasks(n_seeds=2, max_steps=10)
    first = run_sweep(tasks[:3], workers=1, results=results, show_progress=False)
    written = results.read_bytes()
    members = written.count(b"\x1f\x8b\x08\x00\x00\x00\x00\x00\x02")  # gzip.compress(..., mtime=0)
    assert members == 3 and gzip.decompress(written).decode().splitlines() == [json.dumps(x) for x in first]
    # a writer killed mid-member: the torn member is cut off, the complete ones stay as they were
    torn = gzip.compress(b'{"schema": "swarm-eval-episode/1", "key": "torn"}\n', mtime=0)
    with results.open("ab") as handle:
        handle.write(torn[: len(torn) // 2])
    assert read_lines(results) == first and results.read_bytes() == written
    lines = run_sweep(tasks, workers=1, results=results, resume=True, show_progress=False)
    assert results.read_bytes().startswith(written)  # nothing already written is rewritten
    assert [line["key"] for line in read_lines(results)] == [t.key for t in tasks]
    assert lines[:3] == first


def test_plain_and_gzip_results_hold_the_same_text(tmp_path):
    lines = [{"schema": "swarm-eval-episode/1", "key": str(i), "values": list(range(i))} for i in range(5)]
    for name in ("a.jsonl", "a.jsonl.gz"):
        with LineWriter(tmp_path / name) as writer:
            for line in lines:
                writer.write(line)
    plain = (tmp_path / "a.jsonl").read_bytes()
    assert gzip.decompress((tmp_path / "a.jsonl.gz").read_bytes()) == plain
    assert read_lines(tmp_path / "a.jsonl.gz") == read_lines(tmp_path / "a.jsonl") == lines
    # one member for the whole file reads the same as one member per line
    (tmp_path / "b.jsonl.gz").write_bytes(gzip.compress(plain, mtime=0))
    assert read_lines(tmp_path / "b.jsonl.gz") == lines


def test_a_gzip_results_file_that_is_not_gzip_is_refused(tmp_path):
    bad = tmp_path / "bad.jsonl.gz"
    bad.write_bytes(b'{"schema": "swarm-eval-episode/1"}\n')
    with pytest.raises(ValueError, match="bad.jsonl.gz: not gzip data at byte 0"):
        read_lines(bad)
    inside = tmp_path / "inside.jsonl.gz"
    inside.write_bytes(gzip.compress(b'{"schema": "swarm-eval-episode/1"}', mtime=0))
    with pytest.raises(ValueError, match="inside.jsonl.gz: its gzip members end inside a line"):
        read_lines(inside)


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_exactly_the_expected_episodes(tmp_path):
    results = tmp_path / "killed.jsonl"
    args = [
        "--controller", "nominal", "--scenario", "thesis", "--seeds", "0..5", "--max-steps", "150",
        "--disturbance", "multiplicative", "--distribution", "gaussian", "--workers", "1",
        "--results", str(results), "--no-progress",
    ]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "swarm_env.evaluation.cli", *args], env={**os.environ})
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and (not results.exists() or len(results.read_text().splitlines()) < 2):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = [line["seed"] for line in read_lines(results)]
    assert 2 <= len(partial) < 6, "the sweep must be killed in the middle"
    assert swarm_eval([*args, "--resume", "--json", str(tmp_path / "report.json")]) == 0
    seeds = [line["seed"] for line in read_lines(results)]
    assert sorted(seeds) == list(range(6)) and seeds[: len(partial)] == partial
    report = json.loads((tmp_path / "report.json").read_text())
    assert [e["seed"] for e in report["episodes"]] == list(range(6))


def _wilson_by_hand(k, n, z=1.959964):
    # the score interval solved from |p_hat - p| = z sqrt(p (1 - p) / n) as a quadratic in p
    a, b, c = 1 + z * z / n, -(2 * k / n + z * z / n), (k / n) ** 2
    root = math.sqrt(b * b - 4 * a * c)
    return [(-b - root) / (2 * a), (-b + root) / (2 * a)]


@pytest.mark.parametrize(("k", "n"), [(0, 20), (1, 20), (10, 20), (17, 20), (20, 20), (3, 100), (55, 100)])
def test_wilson_interval_is_the_root_pair_of_the_score_equation(k, n):
    assert wilson_interval(k, n) == pytest.approx(_wilson_by_hand(k, n), abs=1e-12)


def test_interval_numbers_by_hand():
    assert wilson_interval(0, 20)[1] == pytest.approx(3.8415 / 23.8415, abs=1e-4)  # z^2 / (n + z^2)
    assert wilson_interval(0, 0) is None
    with pytest.raises(ValueError, match="0 <= successes <= n"):
        wilson_interval(3, 2)
    # 11/20 against 12/20: p = 0.749 (pooled z-test), not different; 0/100 against 20/100: different
    assert two_proportion_p_value(11, 20, 12, 20) == pytest.approx(0.7491, abs=1e-4)
    assert not rates_differ(11, 20, 12, 20) and rates_differ(0, 100, 20, 100)
    assert bootstrap_median_interval([5.0]) is None and bootstrap_median_interval([2.0, 2.0]) == [2.0, 2.0]
    lo, hi = bootstrap_median_interval(list(range(1, 101)))
    assert lo < 50.5 < hi and hi - lo < 25
    assert bootstrap_median_interval(list(range(1, 101))) == [lo, hi]  # fixed seed: reproducible


def test_summary_intervals_and_p95_come_from_the_episode_lines():
    lines = run_sweep(_tasks(n_seeds=3, max_steps=20), workers=1, show_progress=False)
    summary = summarize(lines)
    n = summary["episodes"]
    k = sum(line["success"] for line in lines)
    assert summary["success_ci95"] == pytest.approx(_wilson_by_hand(k, n))
    c = sum(line["collisions"] > 0 for line in lines)
    assert summary["collision_count"] == c and summary["collision_ci95"] == pytest.approx(_wilson_by_hand(c, n))
    steps = sorted(t for line in lines for t in line["step_solve_ms"])
    assert len(steps) == sum(line["steps"] for line in lines)
    rank = 0.95 * (len(steps) - 1)  # numpy's linear interpolation between order statistics
    low = steps[math.floor(rank)]
    p95 = low + (steps[math.ceil(rank)] - low) * (rank - math.floor(rank))
    assert summary["solve_time_ms_p95"] == pytest.approx(p95, abs=1e-3)
    with pytest.raises(ValueError, match="no episodes"):
        summarize([])


def test_sweep_command_line_errors_are_one_line(capsys, tmp_path):
    assert swarm_eval(["--controller", "greedy", "--max-steps", "0"]) == 2
    assert "max_steps: must be > 0, got 0" in capsys.readouterr().err
    assert swarm_eval(["--controller", "greedy", "--seeds", "5..2"]) == 2
    assert "seeds: empty range" in capsys.readouterr().err
    assert swarm_eval(["--controller", "greedy", "--seeds", "0..2", "--episodes", "3"]) == 2
    assert "either --seeds A..B or --seed/--episodes" in capsys.readouterr().err
    assert swarm_eval(["--controller", "greedy", "--resume"]) == 2
    assert "resume: needs --results" in capsys.readouterr().err
    assert swarm_eval(["--controller", "greedy", "--workers", "0", "--max-steps", "2", "--no-progress"]) == 2
    assert "workers: must be > 0, got 0" in capsys.readouterr().err
    assert swarm_eval(["--controller", "greedy", "--results", str(tmp_path), "--max-steps", "2"]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_a_range_of_layouts_is_one_row_over_all_its_episodes(tmp_path, capsys):
    out = tmp_path / "range.json"
    args = ["--controller", "greedy", "--scenario", "random:N=3,obstacles=1,seed=0..3", "--seeds", "0..1"]
    assert swarm_eval([*args, "--max-steps", "5", "--workers", "1", "--json", str(out), "--no-progress"]) == 0
    report = json.loads(out.read_text())
    assert report["scenario"] == "random:N=3,obstacles=1,seed=0..3" and report["summary"]["episodes"] == 8
    assert {e["scenario"] for e in report["episodes"]} == {f"random:N=3,obstacles=1,seed={k}" for k in range(4)}
    assert "step_solve_ms" not in report["episodes"][0]
    assert "| greedy | random:N=3,obstacles=1,seed=0..3 | 0/8 [0, 32] % |" in capsys.readouterr().out
