"""BenchMARL runs over seeds: their lines linked where train.multirun reads them, its report, the curves."""

import json
import math
import shutil
from pathlib import Path

import pytest

pytest.importorskip("rliable")

from swarm_env.evaluation.stats import format_rate  # noqa: E402
from train.benchmarl_seeds import link_lines, main, read_curve  # noqa: E402

#: The committed reference run: lines of every sweep of train.comparison.mappo_sweeps, settings, curve.
REFERENCE = Path("results/mappo")
FILES = ("episodes", "episodes_mult", "episodes_heldout", "episodes_sampled")


def _copy_run(folder: Path) -> Path:
    folder.mkdir()
    for stem in FILES:
        shutil.copy(REFERENCE / f"{stem}.jsonl.gz", folder)
    for name in ("settings.json", "learning_curve.csv"):
        shutil.copy(REFERENCE / name, folder)
    return folder


def test_links_name_the_conditions_and_leave_out_the_sampled_policy(tmp_path):
    run = _copy_run(tmp_path / "seed0")
    links = link_lines(run)
    assert sorted(link.name for link in links) == ["heldout.jsonl.gz", "thesis.jsonl.gz", "thesis_mult.jsonl.gz"]
    assert sorted(p.name for p in (run / "comparison").iterdir()) == sorted(link.name for link in links)
    assert (run / "comparison" / "thesis.jsonl.gz").read_bytes() == (run / "episodes.jsonl.gz").read_bytes()
    assert not Path((run / "comparison" / "heldout.jsonl.gz").readlink()).is_absolute()  # the folder can move
    link_lines(run)  # again: the links are replaced, not refused
    (run / "episodes_mult.jsonl.gz").unlink()
    with pytest.raises(ValueError, match="no episodes_mult.jsonl.gz"):
        link_lines(run)


def test_the_report_counts_what_the_evaluator_reported(tmp_path):
    """Two copies of the reference run: each row is its swarm-eval/1 report's counts, the IQM that rate exactly."""
    for name in ("seed0", "seed1"):
        _copy_run(tmp_path / name)
    assert main(["--out", str(tmp_path), "--runs", "seed0", "seed1", "--title", "two copies"]) == 0
    text = (tmp_path / "RUNS.md").read_text()
    for report in ("thesis", "thesis_mult", "heldout"):
        summary = json.loads((REFERENCE / f"{report}.json").read_text())["summary"]
        n, ok, collided = summary["episodes"], summary["success_count"], summary["collision_count"]
        assert f"{format_rate(ok, n)} / {format_rate(collided, n)}" in text  # the sampled 30 lines left out
        rate = ok / n
        assert f"| {rate:.3f} [{rate:.3f}, {rate:.3f}] |" in text  # identical runs: no spread to resample
    assert (tmp_path / "learning_curves.png").stat().st_size > 0


def test_read_curve_drops_batches_without_an_ended_episode(tmp_path):
    (tmp_path / "learning_curve.csv").write_text(
        "frames,seconds,episodes,mean_return,mean_reward\n6000,1,0,nan,0.5\n12000,2,3,4.5,0.25\n"
    )
    curve = read_curve(tmp_path)
    assert curve["mean_return"] == ([12000.0], [4.5])
    assert curve["mean_reward"] == ([6000.0, 12000.0], [0.5, 0.25])
    assert not any(math.isnan(v) for v in curve["mean_return"][1])
