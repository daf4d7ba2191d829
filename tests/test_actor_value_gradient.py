import pytest
import torch as th
from fast_settings import FAST

from sb3_criticpi2 import CriticPI2


def test_model_q_is_the_one_step_model_return_and_moves_only_the_actor():
    model = CriticPI2("MlpPolicy", "Pendulum-v1", reward_model="learned", actor_value_gradient=2.5, seed=0, **FAST)
    model.learn(120)
    policy = model.policy
    obs = th.as_tensor(model.replay_buffer.observations[:64, 0]).float()
    action = policy.actor(obs)
    q, (step_obs, step_reward, step_terminated) = model._model_q(obs, action)
    with th.no_grad():
        next_obs = policy.dynamics(obs, action)
        reward, terminated = policy.outcome(obs, action, next_obs)
        expected = reward + model.gamma * (~terminated).float() * policy.critic(next_obs)
    th.testing.assert_close(q, expected)
    for given, reference in ((step_obs, next_obs), (step_reward, reward), (step_terminated, terminated)):
        th.testing.assert_close(given, reference)  # the model step it took, for the imagined targets
        assert not given.requires_grad
    policy.optimizer.zero_grad()
    (-q.mean()).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.actor.parameters())
    for net in (policy.dynamics, policy.reward_model, policy.critic):
        assert all(p.grad is None for p in net.parameters()), type(net).__name__
        assert all(p.requires_grad for p in net.parameters())  # restored


def test_the_value_gradient_raises_the_actors_model_q():
    # Same data and seed: the actor trained with the value-gradient term scores a higher model Q.
    def actor_q(weight: float) -> float:
        model = CriticPI2("MlpPolicy", "Pendulum-v1", reward_model="learned", actor_value_gradient=weight, seed=0, **FAST)
        model.learn(300)
        obs = th.as_tensor(model.replay_buffer.observations[:300, 0]).float()
        with th.no_grad():
            return float(model._model_q(obs, model.policy.actor(obs))[0].mean())

    assert actor_q(2.5) > actor_q(0.0)


@pytest.mark.parametrize("weight", [-1.0, float("nan"), float("inf"), "high", True])
def test_a_bad_weight_is_refused_before_the_env_is_made(weight):
    with pytest.raises(ValueError, match="actor_value_gradient must be a number >= 0"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", actor_value_gradient=weight)


@pytest.mark.parametrize(("env_id", "expected"), [("Pendulum-v1", 0.0), ("Reacher-v5", 2.5)])
def test_auto_follows_the_action_dimension_and_is_saved_as_a_number(env_id, expected, tmp_path):
    # The default: imitation only for a one-dimensional action (Pendulum), the value gradient for more (Reacher: 2).
    model = CriticPI2("MlpPolicy", env_id, seed=0, **FAST)
    assert model.actor_value_gradient == expected
    model.learn(60)
    assert ("train/actor_q" in model.logger.name_to_value) == (expected > 0)
    model.save(tmp_path / "model")
    assert CriticPI2.load(tmp_path / "model").actor_value_gradient == expected


def test_a_string_other_than_auto_is_refused_before_the_env_is_made():
    with pytest.raises(ValueError, match=r"actor_value_gradient must be a number >= 0 .* or 'auto'"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", actor_value_gradient="on")


@pytest.mark.parametrize(
    ("size", "batch", "expected"),
    [
        (64, 256, list(range(0, 256, 4))),
        (64, 100, list(range(0, 100, 2))),
        (64, 64, list(range(64))),
        (None, 32, list(range(32))),
    ],
)
def test_the_value_gradient_rows_are_evenly_spaced_through_the_batch(size, batch, expected):
    model = CriticPI2("MlpPolicy", "Pendulum-v1", value_gradient_batch_size=size, **FAST)
    assert list(range(batch))[model._value_gradient_rows(batch)] == expected


def test_training_runs_the_value_gradient_on_the_sub_batch_only(monkeypatch):
    settings = {**FAST, "batch_size": 32, "actor_value_gradient": 2.5, "value_gradient_batch_size": 8}
    model = CriticPI2("MlpPolicy", "Pendulum-v1", reward_model="learned", seed=0, **settings)
    seen = []
    model_q = model._model_q

    def spy(obs, action):
        seen.append((obs.shape[0], action.shape[0]))
        return model_q(obs, action)

    monkeypatch.setattr(model, "_model_q", spy)
    model.learn(60)
    assert len(seen) == model._n_updates > 0  # once in every update
    assert set(seen) == {(8, 8)}  # on every 4th of the 32 rows


@pytest.mark.parametrize("size", [0, -4, 2.5, "64", True])
def test_a_bad_value_gradient_batch_size_is_refused_before_the_env_is_made(size):
    with pytest.raises(ValueError, match="value_gradient_batch_size must be a positive int or None"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", value_gradient_batch_size=size)


def test_a_delayed_value_gradient_runs_on_every_dth_update_counted_across_rounds(monkeypatch):
    # 5 updates a round, d = 3: the global updates 0, 3, 6, 9, ... run it, whatever round they fall in.
    settings = {**FAST, "actor_value_gradient": 2.5, "value_gradient_delay": 3}
    model = CriticPI2("MlpPolicy", "Pendulum-v1", reward_model="learned", seed=0, **settings)
    seen = []
    model_q = model._model_q

    def spy(obs, action):
        seen.append(model._n_updates)
        return model_q(obs, action)

    monkeypatch.setattr(model, "_model_q", spy)
    model.learn(200)  # 3 rounds of 5 updates: 15 updates
    assert model._n_updates == 15
    assert seen == [0, 0, 5, 5, 10]  # rounds starting at 0, 5, 10 hold updates 0, 3 | 6, 9 | 12


def test_a_delayed_value_gradient_weighs_d_times_as_much_when_it_runs():
    # The first update runs the term: with d = 2 it moves the actor as alpha = 5 on every update does.
    def actor_after_one_update(alpha: float, delay: int) -> list[th.Tensor]:
        settings = {**FAST, "gradient_steps": 1, "actor_value_gradient": alpha, "value_gradient_delay": delay}
        model = CriticPI2("MlpPolicy", "Pendulum-v1", reward_model="learned", seed=0, **settings)
        model.learn(51)
        assert model._n_updates == 1
        return [p.detach().clone() for p in model.policy.actor.parameters()]

    delayed, doubled, single = actor_after_one_update(2.5, 2), actor_after_one_update(5.0, 1), actor_after_one_update(2.5, 1)
    for a, b in zip(delayed, doubled, strict=True):
        th.testing.assert_close(a, b)
    assert any(not th.allclose(a, b) for a, b in zip(delayed, single, strict=True))


@pytest.mark.parametrize("delay", [0, -1, 1.5, "2", True, None])
def test_a_bad_value_gradient_delay_is_refused_before_the_env_is_made(delay):
    with pytest.raises(ValueError, match="value_gradient_delay must be a positive int"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", value_gradient_delay=delay)
