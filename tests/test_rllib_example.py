"""examples/rllib_ppo.py runs one PPO iteration (only where ray[rllib] is installed: its venv pins gymnasium 1.2.2)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo.py"


def _rllib_missing() -> str | None:
    """Why ``ray.rllib`` cannot be used here, or ``None`` when it imports."""
    try:
        import ray.rllib  # noqa: F401
    except ImportError as error:  # ray core alone (extra cluster) lacks RLlib's dependencies
        return f"ray.rllib does not import ({error}); install ray[rllib]==2.60.0 in a venv of its own"
    return None


def _load_example():
    spec = importlib.util.spec_from_file_location("rllib_ppo", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_args_refuse_bad_values():
    args = _load_example().Args
    with pytest.raises(ValueError, match="iterations"):
        args(iterations=0)
    with pytest.raises(ValueError, match="minibatch"):
        args(train_batch=100, minibatch=200)


@pytest.mark.skipif(_rllib_missing() is not None, reason=str(_rllib_missing()))
def test_one_iteration_runs(tmp_path):
    command = [sys.executable, str(EXAMPLE), "--iterations", "1", "--train-batch", "400", "--minibatch", "100"]
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = [line for line in done.stdout.splitlines() if line.startswith("iteration ")]
    # 400 env steps of a 200-step episode: two whole episodes, so a finite mean return.
    assert len(lines) == 1 and lines[0].endswith("env steps 400"), done.stdout[-2000:]
    assert "episode return nan" not in lines[0]


def test_it_starts_a_ray_instance_of_its_own_even_beside_a_cluster(monkeypatch):
    # joining a running cluster (RAY_ADDRESS, or one `ray start` left on the machine) with num_cpus
    # raises: the example must ask for a local instance of its own
    ray = pytest.importorskip("ray")
    calls = []

    class Started(Exception):
        pass

    def init(**kwargs):
        calls.append(kwargs)
        raise Started

    monkeypatch.setattr(ray, "init", init)
    module = _load_example()
    with pytest.raises(Started):
        module.train(module.Args(iterations=1))
    assert calls[0]["address"] == "local" and calls[0]["num_cpus"] == 1
