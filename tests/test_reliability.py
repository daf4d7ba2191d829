"""Bad input fails clearly before any work, nothing saved is lost, interrupted runs resume exactly."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from fast_settings import FAST
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import CheckpointCallback
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_criticpi2 import CriticPI2, RolloutCheckpointCallback


class SpaceEnv(gym.Env):
    """An env with the given spaces (for space checks)."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


BOX1 = spaces.Box(-1.0, 1.0, (1,))
BOX3 = spaces.Box(-np.inf, np.inf, (3,))


@pytest.mark.parametrize(
    "obs_space, act_space, message",
    [
        (BOX3, spaces.Discrete(3), "Discrete(3)"),
        (BOX3, spaces.MultiDiscrete([2, 3]), "MultiDiscrete"),
        (BOX3, spaces.MultiBinary(2), "MultiBinary"),
        (BOX3, spaces.Box(-np.inf, np.inf, (1,)), "bounded action space"),
        (spaces.Box(0, 255, (16, 16, 3), np.uint8), BOX1, "flat (1-D) Box observation spaces only"),
        (spaces.Dict({"a": BOX3}), BOX1, "flat (1-D) Box observation spaces only, got Dict"),
        (spaces.Tuple([BOX3, BOX3]), BOX1, "Tuple"),
    ],
    ids=["discrete", "multidiscrete", "multibinary", "unbounded", "image", "dict", "tuple"],
)
def test_unsupported_spaces_are_named_before_any_work(obs_space, act_space, message):
    with pytest.raises(ValueError) as info:
        CriticPI2("MlpPolicy", SpaceEnv(obs_space, act_space), **FAST)
    assert message in str(info.value)


class ExtraDim(gym.ObservationWrapper):
    def __init__(self, env):
        super().__init__(env)
        low, high = env.observation_space.low, env.observation_space.high
        self.observation_space = spaces.Box(np.append(low, -1.0), np.append(high, 1.0), dtype=np.float64)

    def observation(self, obs):
        return np.append(obs, 0.0)


def test_observation_size_must_match_the_known_reward():
    with pytest.raises(ValueError, match=r"known reward of InvertedPendulum-v5 expects observations of size 4"):
        CriticPI2("MlpPolicy", ExtraDim(gym.make("InvertedPendulum-v5")), **FAST)


# ------------------------------------------------------------------------------ load


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    folder = tmp_path_factory.mktemp("saved")
    model = CriticPI2("MlpPolicy", "InvertedPendulum-v5", seed=0, **FAST)
    model.learn(100)
    model.save(folder / "cpi2.zip")
    SAC("MlpPolicy", "InvertedPendulum-v5", seed=0).save(folder / "sac.zip")
    return folder


def test_load_with_an_env_of_other_spaces_is_refused(saved):
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        CriticPI2.load(saved / "cpi2.zip", env=gym.make("InvertedDoublePendulum-v5"))


def test_load_of_another_algorithms_zip_is_refused(saved):
    with pytest.raises(ValueError, match=r"saved by another algorithm \(its policy is SACPolicy\), not by CriticPI2"):
        CriticPI2.load(saved / "sac.zip")


@pytest.mark.parametrize("damage", ["truncated", "flipped", "not_a_zip", "empty"])
def test_load_of_a_damaged_zip_is_a_clear_error(saved, tmp_path, damage):
    data = (saved / "cpi2.zip").read_bytes()
    if damage == "truncated":
        data = data[: len(data) // 2]
    elif damage == "flipped":
        data = bytearray(data)
        middle = len(data) // 2
        data[middle : middle + 64] = bytes(b ^ 0xFF for b in data[middle : middle + 64])
        data = bytes(data)
    elif damage == "not_a_zip":
        data = b"just some text"
    else:
        data = b""
    path = tmp_path / "damaged.zip"
    path.write_bytes(data)
    with pytest.raises(
        ValueError,
        match=r"damaged\.zip (is not a readable model zip|is corrupted|is not a complete Stable-Baselines3 model zip)",
    ):
        CriticPI2.load(path)
    assert path.read_bytes() == data  # loading never writes


def test_load_of_a_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing_here"):
        CriticPI2.load(tmp_path / "nothing_here")


# -------------------------------------------------------------------- divergence


def test_a_non_finite_loss_stops_training_and_keeps_the_last_good_weights(tmp_path):
    model = CriticPI2("MlpPolicy", "InvertedPendulum-v5", seed=0, **FAST)
    model.learn(100)
    good = {k: v.detach().clone() for k, v in model.policy.named_parameters()}
    real_loss = model.policy.dynamics.loss
    model.policy.dynamics.loss = lambda *args: real_loss(*args) * float("nan")
    with pytest.raises(RuntimeError, match="training loss became non-finite at 150 env steps"):
        model.learn(100, reset_num_timesteps=False)
    model.policy.dynamics.loss = real_loss
    model.save(tmp_path / "after")
    loaded = CriticPI2.load(tmp_path / "after")
    # The weights are those of the last good update (the normalisation statistics, refreshed from the
    # replay data at the start of the failed update, hold no NaN either; unset bounds are +-inf).
    for key, value in loaded.policy.state_dict().items():
        assert not th.isnan(value.float()).any(), key
    for key, value in loaded.policy.named_parameters():
        assert th.equal(value, good[key]), key


# ------------------------------------------------------------------ planner edges


@pytest.mark.parametrize(
    "settings, n_envs",
    [
        (dict(n_samples=1), 1),
        (dict(n_iterations=1), 1),
        (dict(horizon=1), 1),
        (dict(n_samples=1, n_iterations=1, horizon=1), 1),
        ({}, 64),
        (dict(greedy=True, n_samples=1), 3),
    ],
)
def test_planner_edge_settings_give_valid_actions(settings, n_envs):
    model = CriticPI2("MlpPolicy", "InvertedDoublePendulum-v5", seed=0, **{**FAST, **settings})
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n_envs, 9)).astype(np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (n_envs, 1) and np.isfinite(actions).all()
    assert (np.abs(actions) <= model.action_space.high).all()
    if settings.get("n_samples") == 1:
        # One candidate: the mean itself, i.e. the actor's action.
        mean = model.policy.actor(th.as_tensor(obs)).detach().numpy() * model.action_space.high
        np.testing.assert_allclose(actions, mean, atol=1e-5)


# ------------------------------------------------------------------------ resume


class Drift(gym.Env):
    """Deterministic 2-D point pushed by the action; fixed start, 50-step episodes (a reproducible reset)."""

    observation_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.state, self.t = np.array([0.5, -0.5], np.float32), 0
        return self.state.copy(), {}

    def step(self, action):
        self.state = np.clip(self.state + 0.1 * np.array([action[0], -0.5 * action[0]], np.float32), -10, 10)
        self.t += 1
        return self.state.copy(), float(-np.sum(self.state**2)), False, self.t >= 50, {}


def drift_reward(obs, action, next_obs):
    return -(next_obs**2).sum(dim=-1)


def drift_termination(next_obs):
    return th.zeros(next_obs.shape[0], dtype=th.bool)


def make_drift_model(seed):
    return CriticPI2("MlpPolicy", Drift(), seed=seed, reward_fn=drift_reward, termination_fn=drift_termination, **FAST)


def resume(tmp_path, callback_class):
    """Train 400 steps with checkpoints every 200; resume from the one at 200; return both models."""
    uninterrupted = make_drift_model(seed=5)
    uninterrupted.learn(400, callback=callback_class(200, str(tmp_path), save_replay_buffer=True))
    resumed = CriticPI2.load(tmp_path / "rl_model_200_steps.zip", env=Drift())
    resumed.load_replay_buffer(tmp_path / "rl_model_replay_buffer_200_steps.pkl")
    resumed.learn(400 - resumed.num_timesteps, reset_num_timesteps=False)
    return uninterrupted, resumed


def same_parameters(a, b):
    return all(th.equal(v, b.policy.state_dict()[k]) for k, v in a.policy.state_dict().items())


def test_interrupted_and_resumed_run_equals_the_uninterrupted_one(tmp_path):
    """Exact equality: same parameters bit for bit, same evaluation (see RolloutCheckpointCallback)."""
    uninterrupted, resumed = resume(tmp_path, RolloutCheckpointCallback)
    assert resumed.num_timesteps == uninterrupted.num_timesteps == 400
    assert resumed._n_updates == uninterrupted._n_updates
    assert same_parameters(uninterrupted, resumed)
    np.testing.assert_array_equal(uninterrupted.replay_buffer.actions[:400], resumed.replay_buffer.actions[:400])
    ret_a = evaluate_policy(uninterrupted, Drift(), n_eval_episodes=2, deterministic=True)
    ret_b = evaluate_policy(resumed, Drift(), n_eval_episodes=2, deterministic=True)
    assert ret_a == ret_b


def test_sb3_checkpoints_taken_inside_a_step_do_not_resume_exactly(tmp_path):
    """Why RolloutCheckpointCallback exists: SB3's fires before the transition is stored and the update runs."""
    uninterrupted, resumed = resume(tmp_path, CheckpointCallback)
    assert not same_parameters(uninterrupted, resumed)


def test_same_seed_same_run_other_seed_other_run():
    def run(seed):
        model = make_drift_model(seed)
        model.learn(200)
        returns, _ = evaluate_policy(model, Drift(), n_eval_episodes=1, deterministic=True)
        return returns, {k: v.clone() for k, v in model.policy.state_dict().items()}

    (ret_a, params_a), (ret_b, params_b), (_, params_c) = run(1), run(1), run(2)
    assert ret_a == ret_b and all(th.equal(params_a[k], params_b[k]) for k in params_a)
    assert not all(th.equal(params_a[k], params_c[k]) for k in params_a)
