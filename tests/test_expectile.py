import numpy as np
import pytest
import torch as th
from fast_settings import FAST
from torch.nn import functional as F

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.expectile import expectile_loss


def reference_expectile(samples: np.ndarray, tau: float) -> float:
    """The tau-expectile by its fixed point: the mean of the samples weighted tau above it and 1 - tau below."""
    value = float(samples.mean())
    for _ in range(200):
        weights = np.where(samples >= value, tau, 1.0 - tau)
        value = float((weights * samples).sum() / weights.sum())
    return value


def test_the_loss_is_the_asymmetric_square():
    predicted = th.tensor([0.0, 1.0, 2.0, -1.0])
    targets = th.tensor([1.0, 0.0, 2.0, 2.0])  # above, below, equal, above
    # diff = 1, -1, 0, 3: weights 0.8, 0.2, -, 0.8
    expected = 2.0 * (0.8 * 1.0 + 0.2 * 1.0 + 0.0 + 0.8 * 9.0) / 4
    assert expectile_loss(predicted, targets, 0.8).item() == pytest.approx(expected)
    assert expectile_loss(predicted, targets, 0.5).item() == F.mse_loss(predicted, targets).item()


@pytest.mark.parametrize("tau", [0.5, 0.8])
def test_row_weights_make_the_loss_a_weighted_mean(tau):
    predicted = th.tensor([0.0, 1.0, 2.0, -1.0])
    targets = th.tensor([1.0, 0.0, 2.0, 2.0])  # diff = 1, -1, 0, 3
    weights = th.tensor([0.25, 1.0, 1.0, 0.25])
    asymmetry = np.where(np.array([1.0, -1.0, 0.0, 3.0]) < 0, 1 - tau, tau)
    per_row = 2.0 * asymmetry * np.array([1.0, 1.0, 0.0, 9.0])
    expected = (weights.numpy() * per_row).sum() / weights.sum().item()
    assert expectile_loss(predicted, targets, tau, weights).item() == pytest.approx(expected)
    # Equal weights of any size are the unweighted loss.
    equal = expectile_loss(predicted, targets, tau, th.full((4,), 0.3))
    assert equal.item() == pytest.approx(expectile_loss(predicted, targets, tau).item())


@pytest.mark.parametrize("tau", [0.2, 0.5, 0.8, 0.95])
def test_its_minimum_is_the_expectile_of_the_targets(tau):
    samples = np.random.default_rng(0).exponential(2.0, size=400)  # skewed, so each tau has its own answer
    targets = th.as_tensor(samples, dtype=th.float64)
    value = th.zeros(1, dtype=th.float64, requires_grad=True)
    optimizer = th.optim.LBFGS([value], max_iter=200, tolerance_grad=1e-12, tolerance_change=1e-14)

    def closure():
        optimizer.zero_grad()
        loss = expectile_loss(value.expand_as(targets), targets, tau)
        loss.backward()
        return loss

    optimizer.step(closure)
    assert value.item() == pytest.approx(reference_expectile(samples, tau), abs=1e-6)
    if tau == 0.5:
        assert value.item() == pytest.approx(samples.mean(), abs=1e-6)


def test_a_higher_expectile_trains_a_higher_critic_on_the_same_data():
    # Twins on the same seed and data: Pendulum-v1's random early actions give targets that differ between
    # neighbouring states, so the critic fitted to an upper expectile sits above the mean's.
    means = {}
    for tau in (0.5, 0.9):
        model = CriticPI2("MlpPolicy", "Pendulum-v1", critic_expectile=tau, seed=0, **{**FAST, "gradient_steps": 1})
        model.learn(51)
        obs = th.as_tensor(model.replay_buffer.observations[:51, 0], dtype=th.float32)
        model.train(200, model.batch_size)
        with th.no_grad():
            means[tau] = model.policy.critic(obs).mean().item()
    assert means[0.9] > means[0.5] + 0.1


def test_old_steps_at_a_lower_weight_pull_the_critic_less():
    # Twins on the same seed and data, with the rewards of the oldest 100 stored steps lowered by 5 after
    # collection: their targets are 5 lower, so a critic that weighs those steps a tenth sits above one that
    # weighs every step the same. With an age past the data, the weight changes nothing, to the bit.
    values = {}
    for weight, age in ((1.0, 50), (0.1, 50), (0.1, 1000)):
        model = CriticPI2(
            "MlpPolicy",
            "Pendulum-v1",
            critic_old_weight=weight,
            critic_old_age=age,
            seed=0,
            **{**FAST, "gradient_steps": 1},
        )
        model.learn(151)
        model.replay_buffer.rewards[:100] -= 5.0  # steps 0-99, all more than 50 steps behind the newest (150)
        obs = th.as_tensor(model.replay_buffer.observations[:151, 0], dtype=th.float32)
        model.train(200, model.batch_size)
        with th.no_grad():
            values[weight, age] = model.policy.critic(obs)
    assert values[0.1, 50].mean() > values[1.0, 50].mean() + 2.0
    assert th.equal(values[0.1, 1000], values[1.0, 50])


def test_the_expectile_is_saved(tmp_path):
    model = CriticPI2("MlpPolicy", "Pendulum-v1", critic_expectile=0.7, seed=0, **FAST)
    model.save(tmp_path / "model")
    assert CriticPI2.load(tmp_path / "model").critic_expectile == 0.7


def test_the_old_steps_weight_is_saved(tmp_path):
    model = CriticPI2("MlpPolicy", "Pendulum-v1", critic_old_weight=0.25, critic_old_age=300, seed=0, **FAST)
    model.save(tmp_path / "model")
    loaded = CriticPI2.load(tmp_path / "model")
    assert (loaded.critic_old_weight, loaded.critic_old_age) == (0.25, 300)


@pytest.mark.parametrize("weight", [0, 1.5, -0.1, float("nan"), "0.25", True, None])
def test_a_bad_old_steps_weight_is_refused_before_the_env_is_made(weight):
    with pytest.raises(ValueError, match=r"critic_old_weight must be a number in \(0, 1\]"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", critic_old_weight=weight)


@pytest.mark.parametrize("age", [0, -5, 2.5, True, None])
def test_a_bad_old_steps_age_is_refused_before_the_env_is_made(age):
    with pytest.raises(ValueError, match="critic_old_age must be a positive int"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", critic_old_age=age)


@pytest.mark.parametrize("tau", [0, 1, 1.5, -0.1, float("nan"), "0.8", True, None])
def test_a_bad_expectile_is_refused_before_the_env_is_made(tau):
    with pytest.raises(ValueError, match=r"critic_expectile must be a number in \(0, 1\)"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", critic_expectile=tau)
