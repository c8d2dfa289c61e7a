"""Sampled evaluation of a learned policy: reproducible per episode, and the sampling report's paired counts."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from typing import Any

import pytest

from swarm_env.evaluation import sweep
from swarm_env.evaluation.sweep import EpisodeTask, run_task

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "results/dagger_ft/seed1/model.zip"
#: What a line holds that is measured on the machine, not decided by the episode.
TIMING = ("step_solve_ms", "solve_time_ms")


def _task(seed: int, max_steps: int = 300) -> EpisodeTask:
    scenario = f"random:N=3,obstacles=2,seed={seed}"
    return EpisodeTask(
        f"maskable-ppo:{MODEL.relative_to(ROOT)}", scenario, scenario, 0, {"deterministic": False}, {}, max_steps
    )


def _outcome(line: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in line.items() if k not in TIMING}


@pytest.mark.skipif(not MODEL.exists(), reason="the committed DAgger + fine-tuning policy is absent")
def test_sampled_episode_is_the_same_alone_and_after_another(monkeypatch: pytest.MonkeyPatch) -> None:
    """A sampled episode depends on its task only: the same line alone, again, and after another layout's episode.

    Each layout builds its controller afresh and loading the model seeds torch's generator with the
    run's saved seed, so the draws of an episode do not depend on the episodes a worker ran before.
    """
    pytest.importorskip("sb3_contrib")
    monkeypatch.setattr(sweep, "_WORKER_CACHE", {})
    alone = _outcome(run_task(_task(1000000005)))
    monkeypatch.setattr(sweep, "_WORKER_CACHE", {})
    again = _outcome(run_task(_task(1000000005)))
    monkeypatch.setattr(sweep, "_WORKER_CACHE", {})
    run_task(_task(1000000000))
    after = _outcome(run_task(_task(1000000005)))
    assert alone == again == after
    assert alone["settings"] == {"deterministic": False}
    # The comparison sees the draws: the same controller run again (not rebuilt) continues its
    # generator, and on this layout its 300 steps end elsewhere.
    assert _outcome(run_task(_task(1000000005)))["final_distance"] != alone["final_distance"]


def _report() -> Any:
    spec = importlib.util.spec_from_file_location("sampling_report", ROOT / "results/sampling/report.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not (ROOT / "results/sampling/report.py").exists(), reason="no sampling report")
def test_report_paired_split_and_ranges() -> None:
    """The McNemar split counted by hand, its exact p from the binomial sum, and the seed-range membership."""
    report = _report()
    a = {f"s{i}": {"success": ok} for i, ok in enumerate([True, True, True, True, False, True])}
    b = {f"s{i}": {"success": ok} for i, ok in enumerate([False, False, False, False, True, True])}
    # a parks s0..s3 that b does not (4), b parks s4 that a does not (1): p = 2 * P(X <= 1), X ~ Bin(5, 1/2).
    p = 2 * (math.comb(5, 0) + math.comb(5, 1)) / 2**5
    assert report.mcnemar(a, b) == f"+4 / -1, p = {p:.2g}"
    assert report.mcnemar(a, a) == "+0 / -0, p = 1"
    group = "random:N=24,obstacles=4,seed=2000000000..2000000019"
    assert report.in_range("random:N=24,obstacles=4,seed=2000000019", group)
    assert not report.in_range("random:N=24,obstacles=4,seed=2000000020", group)
    assert not report.in_range("random:N=12,obstacles=4,seed=2000000000", group)
