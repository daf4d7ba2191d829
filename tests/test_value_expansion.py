import pytest
import torch as th
from fast_settings import FAST

from sb3_criticpi2 import CriticPI2


def reference_targets(model: CriticPI2, obs: th.Tensor, steps: int) -> tuple[th.Tensor, th.Tensor]:
    """The imagined return of the actor, one step and one state at a time: the targets and whether each terminated."""
    policy = model.policy
    targets, ended = [], []
    with th.no_grad():
        for state in obs:
            state, total, discount, alive = state.unsqueeze(0), 0.0, 1.0, True
            for _ in range(steps):
                action = policy.actor(state)
                next_state = policy.dynamics(state, action)
                reward, terminated = policy.outcome(state, action, next_state)
                total += discount * float(reward)
                discount *= model.gamma
                state = next_state
                if bool(terminated):
                    alive = False
                    break
            if alive:
                total += discount * float(policy.critic_target.bounded(state))
            targets.append(total)
            ended.append(not alive)
    return th.tensor(targets), th.tensor(ended)


@pytest.mark.parametrize("steps", [1, 3])
def test_imagined_targets_match_the_actors_rollout_one_state_at_a_time(steps):
    # InvertedPendulum-v5's known reward and termination: random early data ends every few steps, so
    # some imagined rollouts terminate (no bootstrap) and some do not.
    model = CriticPI2("MlpPolicy", "InvertedPendulum-v5", value_expansion=steps, seed=0, **FAST)
    model.learn(300)
    obs = th.as_tensor(model.replay_buffer.observations[:200, 0], dtype=th.float32)
    expected, ended = reference_targets(model, obs, steps)
    assert ended.any() and not ended.all()
    assert th.allclose(model.imagined_targets(obs), expected, atol=1e-4)


def test_the_critic_trains_on_imagined_targets_only_when_asked(monkeypatch):
    calls = []
    for steps in (0, 2):
        model = CriticPI2("MlpPolicy", "Pendulum-v1", reward_model="learned", value_expansion=steps, seed=0, **FAST)
        targets = model.imagined_targets

        def spy(obs, *first, targets=targets):
            calls.append(obs.shape)
            return targets(obs, *first)

        monkeypatch.setattr(model, "imagined_targets", spy)
        model.learn(150)
        assert model._n_updates >= 10
        if steps == 0:
            assert calls == []
    assert calls == [th.Size([FAST["batch_size"], 3])] * model._n_updates  # once per update, on each batch state


def test_the_critic_moves_towards_the_imagined_targets():
    # Two twins from the same seed and data, one told every target is +50, the other -50: only a critic
    # that trains on the imagined targets tells them apart.
    means = {}
    for target in (50.0, -50.0):
        model = CriticPI2(
            "MlpPolicy", "Pendulum-v1", reward_model="learned", value_expansion=2, seed=0, **{**FAST, "gradient_steps": 1}
        )
        model.learn(51)
        model.imagined_targets = lambda obs, *first, target=target: th.full(obs.shape[:1], target)
        obs = th.as_tensor(model.replay_buffer.observations[:51, 0], dtype=th.float32)
        before = model.policy.critic(obs).mean().item()
        model.train(20, model.batch_size)
        means[target] = model.policy.critic(obs).mean().item() - before
    assert means[50.0] > 0.1 and means[-50.0] < -0.1


@pytest.mark.parametrize("steps", [1, 3])
def test_a_given_first_step_gives_the_same_targets(steps):
    # The update hands over the actor's action and the value gradient's model step; the targets must
    # not change (Reacher-v5: learned reward, value gradient on its 2-D action).
    model = CriticPI2("MlpPolicy", "Reacher-v5", value_expansion=steps, seed=0, **FAST)
    model.learn(100)
    obs = th.as_tensor(model.replay_buffer.observations[:64, 0], dtype=th.float32)
    action = model.policy.actor(obs)
    _, first_step = model._model_q(obs, action)
    expected = model.imagined_targets(obs)
    with th.no_grad():
        th.testing.assert_close(model.imagined_targets(obs, action.detach()), expected, rtol=1e-6, atol=1e-6)
        th.testing.assert_close(model.imagined_targets(obs, action.detach(), first_step), expected, rtol=1e-6, atol=1e-6)
        assert not th.allclose(model.imagined_targets(obs, -action.detach()), expected)  # the action is used
    with pytest.raises(ValueError, match="first_step needs the first_action"):
        model.imagined_targets(obs, None, first_step)


@pytest.mark.parametrize("value_gradient_batch_size", [None, 8])
def test_training_that_shares_the_first_step_learns_the_same_weights(monkeypatch, value_gradient_batch_size):
    # Twins on the same seed: one computes every imagined step itself. With the value gradient on every
    # row (None) the update hands over its model step, on a sub-batch (8) the actor's action only.
    settings = {**FAST, "value_gradient_batch_size": value_gradient_batch_size}
    weights, shared = [], []
    for share in (True, False):
        model = CriticPI2("MlpPolicy", "Reacher-v5", value_expansion=3, seed=0, **settings)
        targets = model.imagined_targets

        def spy(obs, *first, targets=targets, share=share):
            shared.append(len(first) == 2 and first[1] is not None)
            return targets(obs, *first) if share else targets(obs)

        monkeypatch.setattr(model, "imagined_targets", spy)
        model.learn(150)
        weights.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert all(shared) if value_gradient_batch_size is None else not any(shared)
    th.testing.assert_close(weights[0], weights[1], rtol=1e-5, atol=1e-6)


def test_value_expansion_is_saved(tmp_path):
    model = CriticPI2("MlpPolicy", "Pendulum-v1", value_expansion=4, seed=0, **FAST)
    model.save(tmp_path / "model")
    assert CriticPI2.load(tmp_path / "model").value_expansion == 4


@pytest.mark.parametrize("steps", [-1, 1.5, 0.0, "2", True, None])
def test_a_bad_value_expansion_is_refused_before_the_env_is_made(steps):
    with pytest.raises(ValueError, match="value_expansion must be an int >= 0"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", value_expansion=steps)
