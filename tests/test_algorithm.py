import gymnasium as gym
import numpy as np
import pytest
import torch as th
from fast_settings import FAST
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_criticpi2 import MPC, PI2, CriticPI2, CriticPI2Policy


def make_model(env_id="InvertedPendulum-v5", seed=0, **kwargs):
    return CriticPI2("MlpPolicy", env_id, seed=seed, **{**FAST, **kwargs})


def params_of(model):
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def assert_same_params(a, b):
    assert a.keys() == b.keys()
    for key in a:
        assert th.equal(a[key], b[key]), key


def test_save_load_round_trip(tmp_path):
    model = make_model()
    model.learn(150)
    obs = np.stack([model.observation_space.sample() for _ in range(4)])
    actions, _ = model.predict(obs, deterministic=True)
    again, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, again)
    model.save(tmp_path / "cpi2")

    loaded = CriticPI2.load(tmp_path / "cpi2", env=gym.make("InvertedPendulum-v5"))
    assert_same_params(params_of(model), params_of(loaded))
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
    assert loaded.reward_model == "known" and loaded.n_samples == FAST["n_samples"]
    # The optimizer state came along, and learning continues from where it was.
    assert len(loaded.policy.optimizer.state) > 0
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 250
    assert not all(th.equal(v, params_of(model)[k]) for k, v in params_of(loaded).items())


def test_a_model_saved_with_keep_best_plans_with_it_after_load(tmp_path):
    # greedy became False by default: a model trained with the paper's keep-best must keep it.
    make_model(greedy=True).save(tmp_path / "greedy")
    loaded = CriticPI2.load(tmp_path / "greedy")
    assert loaded.greedy and loaded.policy.planner_config.greedy


def test_load_with_other_n_envs_and_policy_only(tmp_path):
    model = make_model()
    model.learn(100)
    model.save(tmp_path / "cpi2")
    vec = make_vec_env("InvertedPendulum-v5", n_envs=3, seed=0)
    loaded = CriticPI2.load(tmp_path / "cpi2", env=vec)
    loaded.learn(150, reset_num_timesteps=False)
    assert loaded.replay_buffer.n_envs == 3

    model.policy.save(tmp_path / "policy.pth")
    policy = CriticPI2Policy.load(tmp_path / "policy.pth")
    obs = np.stack([model.observation_space.sample() for _ in range(2)])
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_get_set_parameters():
    model = make_model()
    other = make_model(seed=1)
    params = model.get_parameters()
    assert set(params) == {"policy", "policy.optimizer"}
    other.set_parameters(params, exact_match=True)
    assert_same_params(params_of(model), params_of(other))
    with pytest.raises(ValueError, match="do not match"):
        other.set_parameters({"policy": params["policy"]}, exact_match=True)
    broken = {**params, "policy": {k: v for k, v in params["policy"].items() if not k.startswith("dynamics.")}}
    with pytest.raises(RuntimeError, match="dynamics"):
        other.set_parameters(broken, exact_match=True)


def test_same_seed_same_actions_other_seed_differs():
    def run(seed):
        model = make_model(seed=seed)
        model.learn(200)
        return model.replay_buffer.actions[:200].copy(), params_of(model)

    actions_a, params_a = run(3)
    actions_b, params_b = run(3)
    np.testing.assert_array_equal(actions_a, actions_b)
    assert_same_params(params_a, params_b)
    actions_c, _ = run(4)
    assert not np.array_equal(actions_a, actions_c)


def test_actor_only_fast_path_and_batched_envs():
    vec = make_vec_env("InvertedDoublePendulum-v5", n_envs=2, seed=0)
    model = CriticPI2("MlpPolicy", vec, seed=0, **FAST)
    model.learn(100)
    obs = vec.reset()
    planned, _ = model.predict(obs, deterministic=True)
    model.policy.plan_in_predict = False
    actor_only, _ = model.predict(obs, deterministic=True)
    expected = model.policy.actor(th.as_tensor(obs, dtype=th.float32)).detach().numpy()
    np.testing.assert_allclose(actor_only, expected, atol=1e-6)
    assert planned.shape == actor_only.shape == (2, 1)
    assert not np.allclose(planned, actor_only)


def test_learned_reward_for_unregistered_env():
    model = make_model(env_id="Pendulum-v1")
    assert model.reward_model == "learned" and model.policy.reward_model is not None
    model.learn(250)  # past the first episode's truncation at 200 steps
    assert model.replay_buffer.timeouts[: model.replay_buffer.size()].any()
    assert np.isfinite(model.logger.name_to_value["train/reward_loss"])
    # Pendulum never terminates (a truncation is not one): the classifier stays off, untrained, predicting none.
    assert not model.policy.reward_model.learns_terminations
    assert "train/termination_loss" not in model.logger.name_to_value
    with pytest.raises(ValueError, match="no reward/termination functions are registered"):
        make_model(env_id="Pendulum-v1", reward_model="known")


def test_bad_spaces_are_rejected_before_work():
    with pytest.raises(ValueError, match="Discrete"):
        make_model(env_id="CartPole-v1")
    with pytest.raises(ValueError, match="reward_model"):
        make_model(reward_model="magic")


def test_recent_window_reaches_the_sampler_and_bad_values_fail(monkeypatch):
    from sb3_criticpi2.buffers import CriticPI2ReplayBuffer

    with pytest.raises(ValueError, match="recent_window"):
        make_model(recent_window=0)
    with pytest.raises(ValueError, match="recent_fraction"):
        make_model(recent_window=10, recent_fraction=1.5)
    calls = []
    sample = CriticPI2ReplayBuffer.sample_sequences

    def recording(self, *args):
        calls.append(args[1:])
        return sample(self, *args)

    monkeypatch.setattr(CriticPI2ReplayBuffer, "sample_sequences", recording)
    make_model(recent_window=40, recent_fraction=0.25).learn(100)
    # 5 updates after 100 steps (train_freq 50, learning_starts 50), each one batch of 3-step sequences.
    assert calls == [(3, None, 40, 0.25)] * 5
    # A growing window: max(40, ceil(0.3 * stored steps)) at the updates after 100, 150 and 200 steps.
    with pytest.raises(ValueError, match="recent_growth"):
        make_model(recent_window=10, recent_growth=-0.1)
    with pytest.raises(ValueError, match="recent_growth"):
        make_model(recent_growth=0.3)  # no window to grow
    calls.clear()
    make_model(recent_window=40, recent_fraction=0.25, recent_growth=0.3, gradient_steps=1).learn(200)
    assert calls == [(3, None, 40, 0.25), (3, None, 45, 0.25), (3, None, 60, 0.25)]
    # A schedule (rl-zoo3's lin_0.8): the share at each update is 0.8 * remaining progress.
    from rl_zoo3.utils import SimpleLinearSchedule

    calls.clear()
    make_model(recent_window=40, recent_fraction=SimpleLinearSchedule(0.8), gradient_steps=1).learn(200)
    assert [c[3] for c in calls] == pytest.approx([0.4, 0.2, 0.0])  # updates after 100, 150, 200 of 200 steps


def test_updates_follow_sb3s_schedule_after_the_random_steps(monkeypatch):
    # As in SB3's off-policy loop: learning_starts random steps, then planning; the first updates after
    # the first train_freq round that ends with more than learning_starts steps. With learning_starts =
    # train_freq (the defaults: 250 and 250), the second round is planned with untrained networks.
    events = []
    train, plan = CriticPI2.train, CriticPI2Policy.plan

    def recording_train(self, *args, **kwargs):
        events.append(("train", self.num_timesteps))
        return train(self, *args, **kwargs)

    def recording_plan(self, *args, **kwargs):
        events.append(("plan", None))
        return plan(self, *args, **kwargs)

    monkeypatch.setattr(CriticPI2, "train", recording_train)
    monkeypatch.setattr(CriticPI2Policy, "plan", recording_plan)
    for algo in (CriticPI2, PI2, MPC):
        events.clear()
        algo("MlpPolicy", "InvertedPendulum-v5", seed=0, **FAST).learn(150)  # train_freq = learning_starts = 50
        assert [e for e in events if e[0] == "train"] == [("train", 100), ("train", 150)], algo
        assert events.index(("train", 100)) == 50, algo  # 50 random steps, 50 planned, then the updates
        assert events.count(("plan", None)) == 100, algo
    # One step less: the first round's last step is planned, and its updates follow at once.
    events.clear()
    make_model(learning_starts=49).learn(100)
    assert [e for e in events if e[0] == "train"] == [("train", 50), ("train", 100)]
    assert events.index(("train", 50)) == 1


def test_learns_inverted_pendulum():
    """
    A fixed seed and a short budget, with the env's entry of ``hyperparams/criticpi2.yml`` (the
    settings the README reports): evaluated after every 250 steps of training (5 deterministic
    episodes, as ``benchmarks/sample_efficiency.py`` does), the return reaches 500 within 2,000
    env steps; a broken planner, critic or model stays far below.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_criticpi2.zoo import model_arguments

    th.set_num_threads(1)
    params, n_timesteps, _ = model_arguments("criticpi2", "InvertedPendulum-v5")
    model = CriticPI2("MlpPolicy", gym.make("InvertedPendulum-v5"), seed=0, **params)
    eval_env = make_vec_env("InvertedPendulum-v5", n_envs=5, seed=100)
    returns = []

    class EvaluateUntil500(BaseCallback):
        """At each rollout's start from 250 to 2,000 steps (after an update); stops at 500 or after 2,000."""

        def _on_rollout_start(self) -> None:
            if 250 * (len(returns) + 1) <= self.num_timesteps <= 2000:
                returns.append(evaluate_policy(model, eval_env, n_eval_episodes=5, deterministic=True)[0])

        def _on_step(self) -> bool:
            return max(returns, default=0.0) < 500 and self.num_timesteps <= 2000

    # The entry's whole run, as a user runs it, so the exploration-noise schedule is the benchmark's.
    model.learn(n_timesteps, callback=EvaluateUntil500())
    assert len(returns) <= 8 and max(returns) >= 500, returns


@pytest.mark.parametrize("greedy", [False, True])
def test_logs_losses_and_planner_statistics(tmp_path, greedy):
    import csv

    from stable_baselines3.common.logger import configure

    model = make_model(tensorboard_log=str(tmp_path / "tb"), greedy=greedy)
    model.learn(60)
    assert (tmp_path / "tb" / "CriticPI2_1").is_dir() and any((tmp_path / "tb" / "CriticPI2_1").iterdir())
    model.set_logger(configure(str(tmp_path / "csv"), ["csv"]))
    model.learn(300, reset_num_timesteps=False, log_interval=1)
    with open(tmp_path / "csv" / "progress.csv") as f:
        rows = list(csv.DictReader(f))

    def column(key):
        return np.array([float(r[key]) for r in rows if r.get(key)])

    for key in ("train/dynamics_loss", "train/critic_loss", "train/actor_loss", "planner/expert_score"):
        assert len(column(key)) > 0 and np.isfinite(column(key)).all(), key
    assert (column("planner/time_ms_per_step") > 0).all()
    if greedy:
        switches = column("planner/greedy_switch_rate")
        assert len(switches) > 0 and ((switches >= 0) & (switches <= 1)).all()
    else:  # the weighted mean never switches: nothing to log
        assert len(column("planner/greedy_switch_rate")) == 0


def test_learning_rate_schedule_reaches_the_optimiser():
    # rl-zoo3's "lin_0.001" (the IDP yaml entry): the rate falls linearly over the run of ``learn``.
    from rl_zoo3.exp_manager import ExperimentManager
    from stable_baselines3.common.callbacks import BaseCallback

    class RecordRate(BaseCallback):
        def __init__(self):
            super().__init__()
            self.rates = []

        def _on_rollout_start(self) -> None:  # after the update of the steps before
            self.rates.append((self.num_timesteps, self.model.policy.optimizer.param_groups[0]["lr"]))

        def _on_step(self) -> bool:
            return True

    model = make_model(**ExperimentManager._preprocess_schedules({"learning_rate": "lin_0.001"}))
    record = RecordRate()
    model.learn(200, callback=record)  # rollouts of 50 steps; updates after 100, 150 and 200 steps
    assert record.rates == [(0, 1e-3), (50, 1e-3), (100, pytest.approx(5e-4)), (150, pytest.approx(2.5e-4))]
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)


def test_exploration_noise_schedule_reaches_the_executed_actions(tmp_path):
    # 0.5 falling to 0 at half of the run: the noise (executed - expert) shrinks, then vanishes.
    from stable_baselines3.common.utils import LinearSchedule

    model = make_model(exploration_noise=LinearSchedule(0.5, 0.0, 0.5), learning_starts=50)
    model.learn(200)
    buffer = model.replay_buffer
    noise = np.abs(buffer.actions[:200, 0] - buffer.expert_actions[:200, 0]).squeeze(-1)  # (200,)
    # Planned steps 50-99 are at progress 0.75-0.5: std 0.25 falling to 0 (noise is clipped at the box).
    assert noise[50:75].mean() > 0.05 and noise[50:75].mean() > 2 * noise[75:100].mean()
    np.testing.assert_array_equal(noise[100:], 0.0)  # std 0 from step 100, at progress 0.5
    # It is saved with the model, and bad values are refused before any work.
    model.save(tmp_path / "m")
    assert CriticPI2.load(tmp_path / "m").exploration_noise_schedule(1.0) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="exploration_noise"):
        make_model(exploration_noise=-0.1)
    # rl-zoo3's lin_0.5 is 0.5 * progress: past total_timesteps (the last rollout of 50 steps ends at
    # 150 of 120) progress is negative, and the noise stays at the schedule's end, 0.
    from rl_zoo3.utils import SimpleLinearSchedule

    model = make_model(exploration_noise=SimpleLinearSchedule(0.5))
    model.learn(120)
    buffer = model.replay_buffer
    np.testing.assert_array_equal(buffer.actions[120:150], buffer.expert_actions[120:150])


def test_known_rewards_refuse_vec_normalize():
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(make_vec_env("InvertedPendulum-v5", n_envs=1))
    with pytest.raises(ValueError, match="VecNormalize"):
        CriticPI2("MlpPolicy", env, **FAST)


class NaNAfter(gym.Wrapper):
    """Returns a NaN observation after a few steps."""

    def __init__(self, env, after=30):
        super().__init__(env)
        self.after, self.t = after, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.t >= self.after:
            obs = obs * np.nan
        return obs, reward, terminated, truncated, info


def test_non_finite_observation_is_a_clear_error():
    env = NaNAfter(gym.make("InvertedDoublePendulum-v5"))
    model = CriticPI2("MlpPolicy", env, seed=0, **FAST)
    with pytest.raises(ValueError, match=r"non-finite (terminal )?observation"):
        model.learn(200)


def test_save_is_atomic(tmp_path, monkeypatch):
    model = make_model()
    model.save(tmp_path / "cpi2")
    before = (tmp_path / "cpi2.zip").read_bytes()

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("pathlib.Path.write_bytes", crash)
    with pytest.raises(OSError, match="disk full"):
        model.save(tmp_path / "cpi2")
    assert (tmp_path / "cpi2.zip").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cpi2.zip"]
    monkeypatch.undo()
    assert CriticPI2.load(tmp_path / "cpi2").n_samples == FAST["n_samples"]


def test_unseeded_model_keeps_its_planner_seed_through_save_load(tmp_path):
    model = make_model(seed=None)
    other = make_model(seed=None)
    assert model.planner_seed != other.planner_seed
    obs = np.stack([model.observation_space.sample() for _ in range(3)])
    model.save(tmp_path / "m")
    loaded = CriticPI2.load(tmp_path / "m")
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_a_generator_state_of_another_device_kind_is_seeded_from(caplog):
    """A model saved on a GPU (a 16-byte CUDA generator state) loads on a machine without one."""
    cuda_state = th.arange(16, dtype=th.uint8)  # the size of a CUDA generator's get_state()
    models = [make_model(seed=0), make_model(seed=0)]
    obs = np.stack([models[0].observation_space.sample() for _ in range(3)])
    expected = models[0].predict(obs, deterministic=True)[0]
    with caplog.at_level("WARNING", logger="sb3_criticpi2.policies"):
        for model in models:
            model.policy.set_generator_state(cuda_state)  # what load does with the saved state
    assert sum("fits no generator" in r.getMessage() for r in caplog.records) == 2
    # Seeded from the state: the same stream on every load, not the seed's own; deterministic actions unchanged.
    draws = [th.randn(4, generator=m.policy.generator) for m in models]
    assert th.equal(draws[0], draws[1]) and not th.equal(draws[0], th.randn(4, generator=th.Generator().manual_seed(0)))
    np.testing.assert_array_equal(models[0].predict(obs, deterministic=True)[0], expected)
    with pytest.raises(RuntimeError):  # the CPU generator itself refuses such a state
        th.Generator().set_state(cuda_state)


def test_baselines_are_planner_configurations_with_their_own_run_names(tmp_path):
    pi2 = PI2("MlpPolicy", "InvertedPendulum-v5", seed=0, tensorboard_log=str(tmp_path), **{**FAST, "horizon": 5})
    config = pi2.policy.planner_config
    assert (config.open_loop, config.use_critic, config.greedy, config.sampling) == (True, False, False, "gaussian")
    assert PI2("MlpPolicy", "InvertedPendulum-v5").horizon == 50
    mpc = MPC("MlpPolicy", "InvertedPendulum-v5")
    config = mpc.policy.planner_config
    assert (config.n_samples, config.n_iterations, config.horizon, config.sampling) == (1000, 1, 50, "uniform")
    critic = [p.detach().clone() for p in pi2.policy.critic.parameters()]
    actor = [p.detach().clone() for p in pi2.policy.actor.parameters()]
    pi2.learn(100)
    # No critic is trained without bootstrapping; the model and the actor are.
    assert all(th.equal(a, b) for a, b in zip(critic, pi2.policy.critic.parameters(), strict=True))
    assert not all(th.equal(a, b) for a, b in zip(actor, pi2.policy.actor.parameters(), strict=True))
    assert [p.name for p in tmp_path.iterdir()] == ["PI2_1"]


def test_value_bounds_contain_every_discounted_return_of_the_replay_data():
    """``bound_values``: at most one terminating step per episode, so the bound is tighter than min r / (1 - gamma)."""
    model = CriticPI2("MlpPolicy", "InvertedDoublePendulum-v5", seed=0, bound_values=True, **{**FAST, "learning_starts": 400})
    model.learn(450)
    buf = model.replay_buffer
    size = buf.size()
    rewards, dones = buf.rewards[:size, 0], buf.dones[:size, 0] * (1 - buf.timeouts[:size, 0])
    low, high = float(model.policy.value_bounds.low), float(model.policy.value_bounds.high)
    returns, ret = [], 0.0
    ends = np.flatnonzero(dones)
    assert len(ends) > 10 and rewards[ends].min() < 0  # IDP pays -penalty on the terminating step
    for t in range(ends[-1], -1, -1):  # returns-to-go of the finished episodes
        ret = rewards[t] + (0.0 if dones[t] else model.gamma * ret)
        returns.append(ret)
    assert low <= min(returns) and max(returns) <= high
    assert low > rewards.min() / (1 - model.gamma)  # the old bound let V go far below any return
    assert low == pytest.approx(min(0.0, rewards[ends].min()), rel=1e-5)


def test_a_feature_constant_in_observations_cannot_blow_up_imagination():
    """
    InvertedDoublePendulum's constraint force is 0 in early observations but not in some terminal
    next observations. Its input std must not stay at the floor: an imagined deviation of 0.01
    would become a z-score of 100 and the model's rollouts would explode.
    """
    model = CriticPI2("MlpPolicy", "InvertedDoublePendulum-v5", seed=0, **{**FAST, "learning_starts": 10_000})
    model.learn(300)
    buf = model.replay_buffer
    size = buf.size()
    assert (buf.observations[:size, 0, 8] == 0).all()
    ends = np.flatnonzero(buf.dones[:size, 0])[:5]
    buf.next_observations[ends, 0, 8] = 10.0  # the cart hit the rail at these terminations
    model._update_normalizers()
    normalizer = model.policy.obs_normalizer
    obs = th.as_tensor(buf.observations[:1, 0], dtype=th.float32)
    deviated = obs.clone()
    deviated[0, 8] += 0.01
    assert (normalizer(deviated) - normalizer(obs)).abs().max() < 1.0
    # Informative features keep their own spread.
    th.testing.assert_close(normalizer.std[:8], th.as_tensor(buf.observations[:size, 0, :8]).float().std(0, unbiased=False))


def test_target_critic_follows_the_critic_by_polyak_averaging():
    model = make_model(tau=0.3, gradient_steps=1)
    model.learn(50)  # learning starts: no update yet
    model._setup_learn(100, None)
    target_before = [p.clone() for p in model.policy.critic_target.parameters()]
    model.train(gradient_steps=1, batch_size=8)
    for before, critic, target in zip(
        target_before, model.policy.critic.parameters(), model.policy.critic_target.parameters(), strict=True
    ):
        th.testing.assert_close(target, 0.7 * before + 0.3 * critic)
        assert not target.requires_grad or target.grad is None
