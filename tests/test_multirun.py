"""Statistics over training runs (train.multirun): the IQM and its stratified bootstrap, the report from lines."""

import gzip
import json

import numpy as np
import pytest

pytest.importorskip("rliable")

from train.multirun import iqm_interval, main  # noqa: E402


def test_iqm_is_the_mean_of_the_middle_half_and_the_interval_brackets_it():
    scores = np.arange(1.0, 9.0).reshape(4, 2)  # 1..8: the middle half is 3, 4, 5, 6
    iqm, lo, hi = iqm_interval(scores, reps=2000)
    assert iqm == pytest.approx(4.5)
    assert 1.0 <= lo <= iqm <= hi <= 8.0 and hi - lo > 0.5


def test_identical_runs_give_a_point_interval_and_runs_stay_within_their_task():
    assert iqm_interval(np.full((3, 2), 0.97)) == pytest.approx([0.97, 0.97, 0.97])
    # Task 0 is always 0 and task 1 always 1 over runs: resampling within each task keeps one of each,
    # so every resample's IQM is 0.5 (a bootstrap mixing tasks would draw all-0 or all-1 samples).
    assert iqm_interval(np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])) == pytest.approx([0.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="scores"):
        iqm_interval(np.zeros(3))


def _line(seed: int, success: bool, collisions: int) -> dict:
    return {
        "schema": "swarm-eval-episode/1",
        "controller": "maskable-ppo:x/model.zip",
        "scenario": f"random:N=3,obstacles=2,seed={1_000_000_000 + seed}",
        "seed": 0,
        "settings": {},
        "overrides": {},
        "max_steps": None,
        "wrapper": None,
        "success": success,
        "collisions": collisions,
    }


def test_report_counts_each_runs_episodes_from_its_lines(tmp_path):
    for name, ok, seed in (("a", 97, 1), ("b", 90, 2)):
        folder = tmp_path / name / "comparison"
        folder.mkdir(parents=True)
        lines = [_line(k, k < ok, int(k == 99)) for k in range(100)]
        with gzip.open(folder / "heldout.jsonl.gz", "wt") as f:
            f.writelines(json.dumps(line) + "\n" for line in lines)
        rounds = [{"robot_steps": 1500, "validation_success_rate": r} for r in (0.5, ok / 100)]
        record = {"settings": {"seed": seed}, "wall_time_s": 60.0, "timesteps_done": 3000, "expert_calls": 1000}
        record["rounds"] = rounds
        (tmp_path / name / "settings.json").write_text(json.dumps(record))
    assert main(["--out", str(tmp_path), "--runs", "a", "b", "--conditions", "heldout", "--report-only"]) == 0
    text = (tmp_path / "RUNS.md").read_text()
    assert "| a | 1 | 97 % [92, 99] (n = 100) / 1 % [0, 5] (n = 100) | 60.0 | 3000 | 1000 |" in text
    assert "| b | 2 | 90 % [83, 94] (n = 100) / 1 % [0, 5] (n = 100)" in text
    # Two runs: the IQM of (0.97, 0.90) is their mean; resamples give 0.90, 0.935 or 0.97.
    assert "| all conditions | 0.935 [0.900, 0.970] |" in text
    assert "(rounds.png)" in text and (tmp_path / "rounds.png").stat().st_size > 1000


def test_training_curves_share_the_robot_steps_every_run_covers():
    from train.multirun import training_curves

    logged = [
        ("a", {"tag": ([0, 100], [0.0, 1.0])}),  # rises linearly to 1 at step 100
        ("b", {"tag": ([10, 50], [0.5, 0.5])}),  # starts later, stops earlier
        ("c", {"other": ([0, 10], [1.0, 1.0])}),  # does not log the tag
    ]
    names, grid, curves = training_curves(logged, "tag", points=5)
    assert names == ["a", "b"]
    np.testing.assert_allclose(grid, [10, 20, 30, 40, 50])
    np.testing.assert_allclose(curves, [[0.1, 0.2, 0.3, 0.4, 0.5], [0.5] * 5])
    names, grid, curves = training_curves(logged, "missing")
    assert names == [] and grid.size == 0 and curves.shape == (0, 0)


def test_report_marks_a_cost_the_run_did_not_record(tmp_path):
    folder = tmp_path / "ref" / "comparison"
    folder.mkdir(parents=True)
    with gzip.open(folder / "heldout.jsonl.gz", "wt") as f:
        f.writelines(json.dumps(_line(k, True, 0)) + "\n" for k in range(4))
    (tmp_path / "ref" / "settings.json").write_text(json.dumps({"settings": {"seed": 1}, "timesteps_done": 999984}))
    assert main(["--out", str(tmp_path), "--runs", "ref", "--conditions", "heldout", "--report-only"]) == 0
    # Wilson for 4 of 4: [4 / (4 + z^2), 1]; for 0 of 4: [0, z^2 / (4 + z^2)], z^2 = 3.84.
    row = "| ref | 1 | 100 % [51, 100] (n = 4) / 0 % [0, 49] (n = 4) | — | 999984 | — |"
    assert row in (tmp_path / "RUNS.md").read_text()
