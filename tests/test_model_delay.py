import pytest
import torch as th
from fast_settings import FAST

from sb3_criticpi2 import CriticPI2


def snapshot(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def changed(before: list[th.Tensor], module: th.nn.Module) -> bool:
    return any(not th.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))


def test_a_delayed_model_trains_on_every_dth_update_counted_across_rounds(monkeypatch):
    # 5 updates a round, d = 3: the global updates 0, 3, 6, 9, 12 train the model, whatever round they fall in.
    model = CriticPI2("MlpPolicy", "Pendulum-v1", reward_model="learned", model_delay=3, seed=0, **FAST)
    seen = []
    loss = model.policy.dynamics.loss

    def spy(*args):
        if th.is_grad_enabled():  # a training update, not the held-out score before a round
            seen.append(model._n_updates)
        return loss(*args)

    monkeypatch.setattr(model.policy.dynamics, "loss", spy)
    model.learn(200)  # 3 rounds of 5 updates: 15 updates
    assert model._n_updates == 15
    assert seen == [0, 0, 5, 5, 10]  # rounds starting at 0, 5, 10 hold updates 0, 3 | 6, 9 | 12


def test_a_skipped_update_leaves_the_model_and_its_heads_and_trains_the_rest():
    model = CriticPI2(
        "MlpPolicy", "Pendulum-v1", reward_model="learned", model_delay=2, seed=0, **{**FAST, "gradient_steps": 1}
    )
    model.learn(51)  # one update, number 0: it trains the model
    assert model._n_updates == 1
    policy = model.policy
    parts = {"dynamics": policy.dynamics, "reward": policy.reward_model, "actor": policy.actor, "critic": policy.critic}
    before = {name: snapshot(net) for name, net in parts.items()}
    model.train(1, model.batch_size)  # update 1: skipped by the model
    assert {name: changed(before[name], net) for name, net in parts.items()} == {
        "dynamics": False,
        "reward": False,
        "actor": True,
        "critic": True,
    }
    before = {name: snapshot(net) for name, net in parts.items()}
    model.train(1, model.batch_size)  # update 2: every part
    assert all(changed(before[name], net) for name, net in parts.items())


@pytest.mark.parametrize("delay", [0, -1, 1.5, "2", True, None])
def test_a_bad_model_delay_is_refused_before_the_env_is_made(delay):
    with pytest.raises(ValueError, match="model_delay must be a positive int"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", model_delay=delay)
