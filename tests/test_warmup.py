"""--value-warmup (train.warmup): within the warm-up only the value network moves, after it the whole policy."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from swarm_env.scenario import load_scenario  # noqa: E402
from train.ppo import TrainSettings, make_callbacks, make_env, make_model  # noqa: E402
from train.warmup import ValueWarmup, value_parameters  # noqa: E402


def _model(algo: str, out: Path):
    # A constant learning rate: annealed, the last rollout's update would have step size 0.
    args = TrainSettings(
        out="unused", algo=algo, n_envs=1, n_steps=16, batch_size=16, n_epochs=2, seed=3, anneal_lr=False
    )
    adapter, stepped = make_env(args, load_scenario("thesis"))
    model, _ = make_model(args, adapter, stepped, out)  # learn() writes its TensorBoard logs under out
    return model


def _snapshot(model) -> dict[str, np.ndarray]:
    return {name: p.detach().numpy().copy() for name, p in model.policy.named_parameters()}


def _moved(before: dict[str, np.ndarray], model) -> set[str]:
    return {name for name, p in model.policy.named_parameters() if not np.array_equal(before[name], p.detach().numpy())}


@pytest.mark.parametrize("algo", ["ppo", "maskable-ppo"])
def test_warmup_moves_only_the_value_network_then_everything(algo, tmp_path):
    model = _model(algo, tmp_path)
    names = dict(model.policy.named_parameters())
    value = {name for name, p in names.items() if any(p is q for q in value_parameters(model.policy))}
    # The value MLP's two layers and the value head, weights and biases.
    assert value == {name for name in names if name.startswith(("mlp_extractor.value_net", "value_net"))}
    assert len(value) == 6
    rollout = 16 * 3  # n_steps x (copies x N robots) robot-steps
    before = _snapshot(model)
    model.learn(total_timesteps=2 * rollout, callback=ValueWarmup(2 * rollout))
    assert _moved(before, model) == value
    assert all(p.requires_grad for p in model.policy.parameters())  # released at the end of training
    before = _snapshot(model)
    model.learn(total_timesteps=rollout, callback=ValueWarmup(0), reset_num_timesteps=True)
    assert _moved(before, model) == set(before)


def test_warmup_is_a_callback_only_when_asked_and_rejects_bad_counts():
    args = TrainSettings(out="unused", algo="maskable-ppo", n_envs=1, eval_random=0, progress=False)
    adapter, _ = make_env(args, load_scenario("thesis"))
    without, _ = make_callbacks(args, load_scenario("thesis"), adapter, Path("unused"))
    assert not any(isinstance(c, ValueWarmup) for c in without)
    warm = TrainSettings(out="unused", algo="maskable-ppo", n_envs=1, eval_random=0, progress=False, value_warmup=9)
    with_warmup, _ = make_callbacks(warm, load_scenario("thesis"), adapter, Path("unused"))
    assert [c.robot_steps for c in with_warmup if isinstance(c, ValueWarmup)] == [9]
    with pytest.raises(ValueError, match="value_warmup: must be >= 0"):
        TrainSettings(out="unused", value_warmup=-1)
    with pytest.raises(ValueError, match="value_warmup: dagger trains no value network"):
        TrainSettings(out="unused", algo="dagger", value_warmup=10)
    with pytest.raises(ValueError, match="value_warmup: expected a count >= 0"):
        ValueWarmup(-1)


def test_temperature_keeps_every_most_probable_motion_and_flattens_the_distribution(tmp_path):
    import torch

    from train.warmup import soften_policy

    model = _model("maskable-ppo", tmp_path)
    obs = torch.as_tensor(
        np.random.default_rng(1).normal(size=(256, model.observation_space.shape[0])), dtype=torch.float32
    )
    obs[:, 4] = obs[:, 4].abs()  # a distance
    with torch.no_grad():
        model.policy.action_net.weight.mul_(20.0)  # a sharp policy, as cloning leaves it
        before = model.policy.get_distribution(obs).distribution.logits.clone()
        soften_policy(model.policy, 4.0)
        after = model.policy.get_distribution(obs).distribution.logits
    # Logits are log-probabilities up to a constant per state: a temperature divides their differences by T.
    np.testing.assert_allclose(
        (after[:, 1] - after[:, 0]).numpy(), (before[:, 1] - before[:, 0]).numpy() / 4.0, rtol=1e-5, atol=1e-6
    )
    np.testing.assert_array_equal(after.argmax(dim=1).numpy(), before.argmax(dim=1).numpy())
    assert after.exp().min() > before.exp().min()
    for bad in (0.0, -1.0, True):
        with pytest.raises(ValueError, match="init_temperature: expected a number > 0"):
            soften_policy(model.policy, bad)
    with pytest.raises(ValueError, match="init_temperature: needs --init"):
        TrainSettings(out="unused", algo="maskable-ppo", init_temperature=3.0)
