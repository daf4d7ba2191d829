import gymnasium as gym
import pytest
from fast_settings import FAST
from gymnasium.envs.classic_control import PendulumEnv
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.discount import discount_for_limit, episode_limit


@pytest.mark.parametrize(
    ("limit", "gamma"),
    [
        (20, 0.9),
        (50, 0.9),
        (60, 1 - 5 / 60),
        (100, 0.95),
        (200, 0.975),
        (400, 0.9875),
        (500, 0.99),
        (1000, 0.99),
        (None, 0.99),
    ],
)
def test_discount_for_limit(limit, gamma):
    # clip(1 - 5 / T, 0.9, 0.99): an effective horizon of a fifth of the episode, within SB3's 0.99.
    assert discount_for_limit(limit) == pytest.approx(gamma)


@pytest.mark.parametrize(
    ("env_id", "limit"), [("Reacher-v5", 50), ("Pendulum-v1", 200), ("InvertedPendulum-v5", 1000), ("HalfCheetah-v5", 1000)]
)
def test_episode_limit_of_registered_envs(env_id, limit):
    assert episode_limit(make_vec_env(env_id, n_envs=2)) == limit


def test_episode_limit_of_unregistered_envs():
    assert episode_limit(DummyVecEnv([PendulumEnv])) is None
    assert episode_limit(DummyVecEnv([lambda: TimeLimit(PendulumEnv(), 60)])) == 60
    assert episode_limit(DummyVecEnv([lambda: gym.make("Pendulum-v1", max_episode_steps=80)])) == 80


def test_episode_limit_of_subprocess_envs():
    # The wrapper's limit is asked for only where the env has it: a SubprocVecEnv worker dies on
    # get_attr of a missing attribute.
    for make, limit in ((PendulumEnv, None), (lambda: TimeLimit(PendulumEnv(), 60), 60)):
        env = SubprocVecEnv([make, make], start_method="fork")
        try:
            assert episode_limit(env) == limit
        finally:
            env.close()


def test_mixed_limits_are_refused():
    env = DummyVecEnv([lambda: gym.make("Pendulum-v1", max_episode_steps=80), lambda: gym.make("Pendulum-v1")])
    with pytest.raises(ValueError, match=r"different limits \[80, 200\]; pass gamma and exploration_noise explicitly"):
        CriticPI2("MlpPolicy", env, **FAST)
    with pytest.raises(ValueError, match=r"^gamma='auto' follow.*; pass gamma explicitly"):
        CriticPI2("MlpPolicy", env, exploration_noise=0.1, **FAST)
    assert CriticPI2("MlpPolicy", env, gamma=0.9, exploration_noise=0.1, **FAST).gamma == 0.9


def test_the_default_discount_follows_the_episode_limit():
    for env_id, gamma in (("Reacher-v5", 0.9), ("Pendulum-v1", 0.975), ("InvertedPendulum-v5", 0.99)):
        model = CriticPI2("MlpPolicy", env_id, **FAST)
        assert model.gamma == pytest.approx(gamma)
        assert model.policy.gamma == model.gamma  # the planner's score (eq. 13) discounts with it too
    assert CriticPI2("MlpPolicy", "Pendulum-v1", gamma=0.99, **FAST).gamma == 0.99


def test_a_loaded_model_keeps_its_discount(tmp_path):
    model = CriticPI2("MlpPolicy", "Pendulum-v1", **FAST)
    model.save(tmp_path / "m")
    # An env with another limit does not change the saved number.
    loaded = CriticPI2.load(tmp_path / "m", env=gym.make("Pendulum-v1", max_episode_steps=1000))
    assert loaded.gamma == pytest.approx(0.975) and loaded.policy.gamma == loaded.gamma


def test_bad_gamma_is_refused_before_the_env_is_made():
    with pytest.raises(ValueError, match="gamma must be a number or 'auto'"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", gamma="episode")
