import gymnasium as gym
import numpy as np
import pytest
import torch as th
from fast_settings import FAST

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.colored_noise import ColoredNoise, colored_sequences


def lag1(x: th.Tensor) -> float:
    """:return: the lag-1 autocorrelation of (n, length) sequences, pooled"""
    x = x - x.mean(dim=1, keepdim=True)
    return float((x[:, 1:] * x[:, :-1]).mean() / x.var())


@pytest.mark.parametrize(
    ("beta", "variance"),
    # colorednoise.powerlaw_psd_gaussian(beta, (2000, 1000)), the reference implementation of the same
    # method (Timmer & Koenig), gave variances 1.074 (beta 1) and 1.294 (beta 2): the zero-frequency
    # bin adds to the unit variance of the rest.
    [(0.0, 1.0), (1.0, 1.074), (2.0, 1.294)],
)
def test_the_sequences_have_the_reference_variance(beta, variance):
    x = colored_sequences(beta, 2000, 1000, th.Generator().manual_seed(0))
    assert x.shape == (2000, 1000) and x.dtype == th.float32
    assert float(x.var()) == pytest.approx(variance, rel=0.03)


def test_the_spectrum_falls_as_one_over_f_to_the_beta():
    for beta in (0.0, 1.0, 2.0):
        x = colored_sequences(beta, 4000, 512, th.Generator().manual_seed(1)).double()
        power = (th.fft.rfft(x, dim=-1).abs() ** 2).mean(dim=0)[1:-1]  # (F - 2,) periodogram without DC, Nyquist
        freqs = th.fft.rfftfreq(512, dtype=th.float64)[1:-1]
        slope = np.polyfit(np.log(freqs.numpy()), np.log(power.numpy()), 1)[0]
        assert slope == pytest.approx(-beta, abs=0.05), beta


def test_pink_noise_is_correlated_in_time_and_white_is_not():
    generator = th.Generator().manual_seed(2)
    assert lag1(colored_sequences(1.0, 500, 1000, generator)) > 0.5
    assert abs(lag1(colored_sequences(0.0, 500, 1000, generator))) < 0.02


def test_the_same_generator_state_gives_the_same_noise():
    a = colored_sequences(1.0, 3, 100, th.Generator().manual_seed(3))
    b = colored_sequences(1.0, 3, 100, th.Generator().manual_seed(3))
    assert th.equal(a, b)


def test_a_sequence_restarts_at_an_episode_end_and_when_used_up():
    noise = ColoredNoise(1.0, n_envs=2, act_dim=3, length=4)
    generator = th.Generator().manual_seed(4)
    steps = [noise.sample(generator) for _ in range(3)]
    assert steps[0].shape == (2, 3)
    first = noise._sequences.clone()  # (n_envs, act_dim, length)
    assert th.equal(th.stack(steps, dim=-1), first[:, :, :3])
    noise.reset(1)
    step = noise.sample(generator)
    assert th.equal(step[0], first[0, :, 3])  # env 0 goes on with its sequence
    assert not th.equal(noise._sequences[1], first[1])  # env 1 drew a new one and took its first step
    assert th.equal(step[1], noise._sequences[1, :, 0])
    step = noise.sample(generator)  # env 0's sequence is used up: a new one
    assert th.equal(step[0], noise._sequences[0, :, 0]) and not th.equal(noise._sequences[0], first[0])


def test_training_executes_the_colored_noise_with_the_scheduled_std(monkeypatch):
    drawn = []
    sample = ColoredNoise.sample

    def recording_sample(self, generator, device="cpu"):
        drawn.append(sample(self, generator, device))
        return drawn[-1]

    monkeypatch.setattr(ColoredNoise, "sample", recording_sample)
    model = CriticPI2("MlpPolicy", "Pendulum-v1", exploration_noise=0.3, exploration_noise_beta=1.0, seed=0, **FAST)
    model.learn(400)
    assert len(drawn) == 400 - FAST["learning_starts"]  # one draw per planned step
    noise = th.cat(drawn).numpy()  # (350, 1)
    buffer = model.replay_buffer
    planned = slice(FAST["learning_starts"], 400)
    expected = np.clip(buffer.expert_actions[planned, 0] + 0.3 * noise, -1.0, 1.0)
    np.testing.assert_allclose(buffer.actions[planned, 0], expected, atol=1e-6)
    inside = slice(FAST["learning_starts"], 200)  # one episode's steps: a single pink sequence
    steps = noise[: inside.stop - inside.start, 0]
    assert np.corrcoef(steps[1:], steps[:-1])[0, 1] > 0.5


def test_the_sequence_follows_the_episode_limit_and_a_loaded_model_keeps_the_colour(tmp_path):
    model = CriticPI2("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=50), exploration_noise_beta=1.0, **FAST)
    assert model._colored_noise.length == 50
    model.save(tmp_path / "m")
    loaded = CriticPI2.load(tmp_path / "m", env=gym.make("Pendulum-v1"))
    assert loaded.exploration_noise_beta == 1.0 and loaded._colored_noise.length == 200
    assert CriticPI2("MlpPolicy", "Pendulum-v1", **FAST)._colored_noise is None  # white: the plain draws


@pytest.mark.parametrize("beta", [-0.5, 2.5, "pink", True])
def test_a_bad_colour_is_refused_before_the_env_is_made(beta):
    with pytest.raises(ValueError, match="exploration_noise_beta must be a number in"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", exploration_noise_beta=beta)
