"""swarm-ablation: the committed report is rebuilt from its lines, and the default configs are the committed ones."""

import shutil
from pathlib import Path

from baselines.experiments.ablation import BY_KEY, DEFAULT_CONFIGS, main, tasks_for
from swarm_env.evaluation.sweep import read_lines

RESULTS = Path(__file__).resolve().parent.parent / "results" / "ablation"


def test_the_committed_report_is_rebuilt_from_its_lines(tmp_path):
    for name in ("episodes.jsonl.gz", "seconds.txt"):
        shutil.copy(RESULTS / name, tmp_path)
    assert main(["--out", str(tmp_path), "--report-only"]) == 0
    assert (tmp_path / "ablation.md").read_text() == (RESULTS / "ablation.md").read_text()
    assert (tmp_path / "ablation.png").stat().st_size > 10_000


def test_the_default_configs_are_every_committed_episode():
    have = {line["key"] for line in read_lines(RESULTS / "episodes.jsonl.gz")}
    configs = [BY_KEY[key] for key in DEFAULT_CONFIGS]
    wanted = {task.key for config in configs for task in tasks_for(config, 100, config.layouts)}
    assert wanted == have and len(have) == 100 * len(configs) + 100 * 3  # three configs also on 100 layouts
