"""``bf16_training``: an update's matrix products through oneDNN with bfloat16 inputs allowed."""

import pytest
import torch as th
from fast_settings import FAST

from sb3_criticpi2 import CriticPI2, planning_networks
from sb3_criticpi2.planning_networks import bf16_matmul, bf16_supported

needs_flag = pytest.mark.skipif(not bf16_supported(), reason="oneDNN's matmul precision flag needs torch >= 2.9")


@needs_flag
def test_the_block_allows_bf16_inside_and_gives_the_setting_back():
    matmul = th.backends.mkldnn.matmul
    previous = matmul.fp32_precision
    with bf16_matmul():
        assert matmul.fp32_precision == "bf16"
    assert matmul.fp32_precision == previous
    with pytest.raises(RuntimeError, match="inside"):
        with bf16_matmul():
            raise RuntimeError("inside")
    assert matmul.fp32_precision == previous
    with bf16_matmul(False):
        assert matmul.fp32_precision == previous


@needs_flag
def test_an_update_runs_with_bf16_allowed_and_planning_does_not():
    # The flag as the networks see it: inside train for every forward pass of the update, never while the
    # planner acts in collection, and the caller's setting is back after learn.
    model = CriticPI2("MlpPolicy", "Pendulum-v1", bf16_training=True, seed=0, **FAST)
    seen = {"train": set(), "plan": set()}
    matmul = th.backends.mkldnn.matmul
    critic, dynamics = model.policy.critic, model.policy.dynamics
    original_train = model.train
    phase = ["plan"]

    def train(*args, **kwargs):
        phase[0] = "train"
        try:
            original_train(*args, **kwargs)
        finally:
            phase[0] = "plan"

    def record(module, inputs):
        seen[phase[0]].add(matmul.fp32_precision)

    model.train = train
    hooks = [critic.register_forward_pre_hook(record), dynamics.register_forward_pre_hook(record)]
    previous = matmul.fp32_precision
    model.learn(120)
    for hook in hooks:
        hook.remove()
    assert seen["train"] == {"bf16"}
    assert "bf16" not in seen["plan"]
    assert matmul.fp32_precision == previous


@needs_flag
def test_training_with_bf16_allowed_fits_as_float32_does():
    # Twins on the same seed and data, 200 updates each: the critic and the dynamics model land where the
    # float32 ones do, within bfloat16's rounding of the inputs (~4e-3 of a value) where oneDNN rounds, and
    # to float32's rounding where it computes in float32.
    fitted = {}
    for flag in (False, True):
        model = CriticPI2("MlpPolicy", "Pendulum-v1", bf16_training=flag, seed=0, **{**FAST, "gradient_steps": 1})
        model.learn(151)
        buffer = model.replay_buffer
        obs = th.as_tensor(buffer.observations[:151, 0], dtype=th.float32)
        actions = th.as_tensor(buffer.actions[:151, 0], dtype=th.float32)
        next_obs = th.as_tensor(buffer.next_observations[:151, 0], dtype=th.float32)
        model.train(200, model.batch_size)
        with th.no_grad():
            fitted[flag] = (model.policy.critic(obs), model.policy.dynamics.loss(obs, actions, next_obs).item())
    (values, dynamics_loss), (values_bf16, dynamics_loss_bf16) = fitted[False], fitted[True]
    assert (values_bf16 - values).abs().max() < 0.05 * values.abs().max()
    assert dynamics_loss_bf16 == pytest.approx(dynamics_loss, rel=0.1)


def test_the_setting_is_saved(tmp_path):
    if not bf16_supported():
        pytest.skip("oneDNN's matmul precision flag needs torch >= 2.9")
    model = CriticPI2("MlpPolicy", "Pendulum-v1", bf16_training=True, seed=0, **FAST)
    model.save(tmp_path / "model")
    assert CriticPI2.load(tmp_path / "model").bf16_training is True
    assert CriticPI2("MlpPolicy", "Pendulum-v1", seed=0, **FAST).bf16_training is False


@pytest.mark.parametrize("value", [1, "yes", None, 1.0])
def test_a_bad_setting_is_refused_before_the_env_is_made(value):
    with pytest.raises(ValueError, match="bf16_training must be True or False"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", bf16_training=value)


def test_it_is_refused_where_torch_lacks_the_flag(monkeypatch):
    monkeypatch.setattr(planning_networks, "bf16_supported", lambda: False)
    with pytest.raises(ValueError, match=r"bf16_training=True needs torch >= 2\.9"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", bf16_training=True)
