"""The BenchMARL task: members for the built-in scenarios, specs from the native env, tiny MAPPO and IPPO runs."""

import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from benchmarl.algorithms import (  # noqa: E402
    IppoConfig,
    IqlConfig,
    IsacConfig,
    MappoConfig,
    MasacConfig,
    QmixConfig,
    VdnConfig,
)
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models import MlpConfig  # noqa: E402

from swarm_env.benchmarl import ParkingTask, ParkingTaskClass  # noqa: E402
from swarm_env.scenario import builtin_scenarios  # noqa: E402


def test_one_member_per_builtin_scenario():
    assert sorted(m.name.lower() for m in ParkingTask) == builtin_scenarios()


@pytest.mark.parametrize("member", list(ParkingTask))
def test_get_task_needs_no_yaml(member):
    task = member.get_task()
    assert isinstance(task, ParkingTaskClass)
    assert task.config == {"scenario": member.name.lower()}
    assert member.get_from_yaml() == task
    env = task.get_env_fun(num_envs=3, continuous_actions=False, seed=0, device="cpu")()
    n = env.n_robots
    assert task.group_map(env) == {"robot": [f"robot_{i}" for i in range(n)]}
    assert task.observation_spec(env)["robot", "observation"].shape == (n, env.sim.task.settings.obs_dim)
    assert list(task.observation_spec(env).keys()) == ["robot"]
    state = task.state_spec(env)["state"]
    assert state.shape == (6 * n,) and state.dtype == torch.float32
    assert task.action_spec(env)["robot", "action"].shape == (n,)
    assert task.max_steps(env) == env.scenario.max_steps
    assert task.action_mask_spec(env) is None and not task.has_render(env)


def test_refusals():
    with pytest.raises(ValueError, match="scenario"):
        ParkingTaskClass("THESIS", {"max_steps": 5})
    with pytest.raises(ValueError, match="continuous_actions"):
        ParkingTask.THESIS.get_task().get_env_fun(2, True, 0, "cpu")


#: BenchMARL's algorithms for discrete actions (MADDPG and IDDPG are continuous only).
DISCRETE = [MappoConfig, IppoConfig, MasacConfig, IsacConfig, QmixConfig, VdnConfig, IqlConfig]


def _experiment(algorithm, tmp_path, member=ParkingTask.THESIS, frames=48, **env):
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = 2 * frames
    config.on_policy_collected_frames_per_batch = config.off_policy_collected_frames_per_batch = frames
    config.on_policy_n_envs_per_worker = config.off_policy_n_envs_per_worker = 4  # the native env's batch size
    config.on_policy_minibatch_size = 16
    config.on_policy_n_minibatch_iters = 1
    config.off_policy_n_optimizer_steps = 2
    config.off_policy_train_batch_size = 16
    config.off_policy_memory_size = 1000
    config.evaluation = True
    config.evaluation_interval = frames
    config.evaluation_episodes = 2
    config.render = False
    config.loggers = []
    config.create_json = False
    config.checkpoint_at_end = False
    config.save_folder = str(tmp_path)
    task = member.get_task({"scenario": member.name.lower(), "max_steps": 6, **env})
    return Experiment(
        task=task,
        algorithm_config=algorithm.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=config,
    )


@pytest.mark.parametrize("algorithm", [MappoConfig, IppoConfig])
def test_tiny_experiment_trains(algorithm, tmp_path):
    torch.set_num_threads(1)
    experiment = _experiment(algorithm, tmp_path)
    before = [p.detach().clone() for p in experiment.policy.parameters()]
    experiment.run()
    assert experiment.total_frames == 96
    after = list(experiment.policy.parameters())
    assert any(not torch.equal(b, a) for b, a in zip(before, after, strict=True))  # the policy was trained


@pytest.mark.parametrize("member", list(ParkingTask))
@pytest.mark.parametrize("algorithm", DISCRETE)
def test_every_discrete_algorithm_runs_on_every_scenario(algorithm, member, tmp_path):
    torch.set_num_threads(1)
    experiment = _experiment(algorithm, tmp_path, member)
    experiment.run()
    assert experiment.total_frames == 96


@pytest.mark.parametrize("algorithm", [MappoConfig, QmixConfig])
def test_action_masks_reach_the_policy(algorithm, tmp_path):
    torch.set_num_threads(1)
    task = ParkingTask.THESIS.get_task({"scenario": "thesis", "action_mask": True})
    env = task.get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")()
    assert task.action_mask_spec(env)["robot", "action_mask"].shape == (3, 2)
    assert list(task.observation_spec(env)["robot"].keys()) == ["observation"]
    experiment = _experiment(algorithm, tmp_path, action_mask=True)
    experiment.run()
    assert experiment.total_frames == 96


def test_masked_mappo_collects_and_learns_on_the_masks(tmp_path):
    """BenchMARL's MAPPO with masks: the collection policy and the PPO loss's distribution honour them."""
    torch.set_num_threads(1)
    experiment = _experiment(MappoConfig, tmp_path, ParkingTask.THREE_MOTIONS, action_mask=True)
    td = experiment.test_env.reset()
    n_envs, n = td["robot", "observation"].shape[:2]
    # Robot i of copy b may not take motion (b + i) % 3: two of the three motions allowed.
    banned = (torch.arange(n_envs)[:, None] + torch.arange(n)[None]) % 3
    mask = torch.ones(n_envs, n, 3, dtype=torch.bool)
    mask.scatter_(-1, banned[..., None], False)
    td["robot", "action_mask"] = mask
    for _ in range(30):
        out = experiment.policy(td.clone())
        assert not (out["robot", "action"] == banned).any()
    logits = out["robot", "logits"]
    dist = experiment.losses["robot"].actor_network.get_dist(out)
    for motion in range(3):
        action = torch.full((n_envs, n), motion)
        by_hand = logits[..., motion] - torch.where(mask, logits, -torch.inf).logsumexp(dim=-1)
        got = dist.log_prob(action)
        allowed = banned != motion
        torch.testing.assert_close(got[allowed], by_hand[allowed])
        assert (got[~allowed] < -1e6).all()  # no mass on a banned motion
    # A collected batch keeps each step's mask, every motion taken is allowed, and the loss scores it as collected.
    batch = next(iter(experiment.collector))
    taken = batch["robot", "action_mask"].gather(-1, batch["robot", "action"][..., None])
    assert taken.all()
    with torch.no_grad():
        scored = experiment.losses["robot"].actor_network.get_dist(batch).log_prob(batch["robot", "action"])
    torch.testing.assert_close(scored, batch["robot", "log_prob"])
