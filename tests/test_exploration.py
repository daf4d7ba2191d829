import gymnasium as gym
import numpy as np
import pytest
from fast_settings import FAST
from stable_baselines3.common.utils import LinearSchedule

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.exploration import exploration_noise_for_limit, noise_start_for_limit


@pytest.mark.parametrize(
    ("limit", "start"),
    [(20, 0.05), (50, 0.125), (100, 0.25), (150, 0.375), (200, 0.5), (1000, 0.5), (None, 0.5)],
)
def test_noise_start_for_limit(limit, start):
    # 0.5 * min(1, T / 200): full noise from 200-step episodes on, less on shorter ones.
    assert noise_start_for_limit(limit) == pytest.approx(start)


def test_the_noise_falls_linearly_to_zero_over_the_run():
    schedule = exploration_noise_for_limit(50)
    values = [schedule(progress) for progress in (1.0, 0.75, 0.5, 0.25, 0.0)]
    assert values == pytest.approx([0.125, 0.09375, 0.0625, 0.03125, 0.0])


def test_the_default_noise_follows_the_episode_limit():
    for env_id, start in (("Reacher-v5", 0.125), ("Pendulum-v1", 0.5), ("InvertedPendulum-v5", 0.5)):
        model = CriticPI2("MlpPolicy", env_id, **FAST)
        assert isinstance(model.exploration_noise, LinearSchedule)
        assert model.exploration_noise_schedule(1.0) == pytest.approx(start), env_id
        assert model.exploration_noise_schedule(0.5) == pytest.approx(start / 2), env_id
    given = CriticPI2("MlpPolicy", "Reacher-v5", exploration_noise=0.3, **FAST)
    assert given.exploration_noise_schedule(0.1) == pytest.approx(0.3)  # a number stays constant


def test_the_executed_actions_carry_the_limit_noise():
    # Pendulum cut to 50-step episodes: noise std 0.125 falling to 0, so executed - expert stays small,
    # where its own limit of 200 steps gives 0.5.
    def noise_of(env: gym.Env) -> float:
        model = CriticPI2("MlpPolicy", env, seed=0, **FAST)
        model.learn(100)
        buffer = model.replay_buffer
        return float(np.abs(buffer.actions[50:75] - buffer.expert_actions[50:75]).mean())  # steps at progress 0.5-0.25

    short, long = noise_of(gym.make("Pendulum-v1", max_episode_steps=50)), noise_of(gym.make("Pendulum-v1"))
    assert 0.0 < short < 0.5 * long


def test_a_loaded_model_keeps_its_noise(tmp_path):
    model = CriticPI2("MlpPolicy", "Reacher-v5", **FAST)
    model.save(tmp_path / "m")
    # An env with another limit does not change the saved schedule.
    loaded = CriticPI2.load(tmp_path / "m", env=gym.make("Reacher-v5", max_episode_steps=1000))
    assert loaded.exploration_noise_schedule(1.0) == pytest.approx(0.125)


def test_bad_noise_is_refused_before_the_env_is_made():
    with pytest.raises(ValueError, match="exploration_noise must be a number, a schedule or 'auto'"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", exploration_noise="episode")


def test_auto_needs_an_env():
    with pytest.raises(ValueError, match="exploration_noise='auto' follows the env's episode limit: give an env"):
        CriticPI2("MlpPolicy", None, gamma=0.99, _init_setup_model=True)
