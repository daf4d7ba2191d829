"""``bf16_training``: an update's matrix products through oneDNN with bfloat16 inputs allowed."""

import pytest
import torch as th
from fast_settings import FAST

from sb3_criticpi2 import CriticPI2, criticpi2, planning_networks
from sb3_criticpi2.planning_networks import (
    bf16_matmul,
    bf16_supported,
    bf16_training_pays,
    onednn_bf16_path,
    onednn_keeps_float32,
)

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
@pytest.mark.parametrize("setting, pays, active", [(True, False, True), ("auto", True, True), ("auto", False, False)])
def test_an_update_runs_with_bf16_allowed_and_planning_does_not(monkeypatch, setting, pays, active):
    # The flag as the networks see it: inside train for every forward pass of the update where the setting
    # (or "auto" on this machine) asks for it, never while the planner acts in collection, and the caller's
    # setting is back after learn.
    monkeypatch.setattr(criticpi2, "bf16_training_pays", lambda device: pays)
    monkeypatch.setattr(planning_networks, "onednn_bf16_path", lambda: True)  # no warning on a CPU without it
    model = CriticPI2("MlpPolicy", "Pendulum-v1", bf16_training=setting, seed=0, **FAST)
    assert model.bf16_training == setting and model.bf16_training_active is active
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

    original_plan = model.policy.plan

    def plan(*args, **kwargs):  # the planner's folded networks are not the modules: record here
        seen["plan"].add(matmul.fp32_precision)
        return original_plan(*args, **kwargs)

    model.train = train
    model.policy.plan = plan
    hooks = [critic.register_forward_pre_hook(record), dynamics.register_forward_pre_hook(record)]
    previous = matmul.fp32_precision
    model.learn(120)
    for hook in hooks:
        hook.remove()
    assert seen["train"] == {"bf16"} if active else "bf16" not in seen["train"]
    assert seen["train"] and seen["plan"] and "bf16" not in seen["plan"]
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


def test_the_setting_is_saved_and_auto_is_resolved_where_the_model_loads(tmp_path, monkeypatch):
    if not bf16_supported():
        pytest.skip("oneDNN's matmul precision flag needs torch >= 2.9")
    model = CriticPI2("MlpPolicy", "Pendulum-v1", bf16_training=True, seed=0, **FAST)
    model.save(tmp_path / "model")
    assert CriticPI2.load(tmp_path / "model").bf16_training is True
    monkeypatch.setattr(criticpi2, "bf16_training_pays", lambda device: True)
    model = CriticPI2("MlpPolicy", "Pendulum-v1", seed=0, **FAST)
    assert model.bf16_training == "auto" and model.bf16_training_active is True
    model.save(tmp_path / "auto")
    monkeypatch.setattr(criticpi2, "bf16_training_pays", lambda device: False)  # another machine
    loaded = CriticPI2.load(tmp_path / "auto")
    assert loaded.bf16_training == "auto" and loaded.bf16_training_active is False


@pytest.mark.parametrize("value", [1, "yes", None, 1.0, "Auto"])
def test_a_bad_setting_is_refused_before_the_env_is_made(value):
    with pytest.raises(ValueError, match="bf16_training must be True, False or 'auto'"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", bf16_training=value)


@pytest.mark.parametrize(
    "device, vendor, path, keeps, pays",
    [
        ("cpu", "AuthenticAMD", True, True, True),
        ("cpu", "AuthenticAMD", True, False, False),  # oneDNN would round: the math would change
        ("cpu", "AuthenticAMD", False, True, False),  # AVX2 only: torch keeps MKL's products anyway
        ("cpu", "GenuineIntel", True, True, False),  # MKL's own kernels
        ("cpu", "", True, True, False),  # a vendor the OS does not tell
        ("cuda", "AuthenticAMD", True, True, False),
    ],
)
def test_auto_turns_it_on_only_on_amd_cpus_where_onednn_computes_float32(monkeypatch, device, vendor, path, keeps, pays):
    monkeypatch.setattr(planning_networks, "cpuinfo", lambda field: vendor if field == "vendor_id" else "")
    monkeypatch.setattr(planning_networks, "onednn_bf16_path", lambda: path)
    monkeypatch.setattr(planning_networks, "onednn_keeps_float32", lambda: keeps)
    assert bf16_training_pays(th.device(device)) is pays


@needs_flag
def test_the_flag_changes_the_products_only_where_torch_has_the_onednn_path():
    # Where torch's check says no (AVX2 only), MKL computes the product under the flag, bit for bit; where it
    # says yes, oneDNN does, which rounds differently (6e-7 on an AMD EPYC with AVX-512, ~1e-3 with AMX).
    generator = th.Generator().manual_seed(0)
    x, w = th.randn(64, 256, generator=generator), th.randn(256, 256, generator=generator)
    with th.no_grad():
        reference = th.nn.functional.linear(x, w)
        with bf16_matmul():
            product = th.nn.functional.linear(x, w)
    assert th.equal(product, reference) is not onednn_bf16_path()


@pytest.mark.parametrize("setting, warns", [(True, True), ("auto", False), (False, False)])
def test_true_warns_where_it_would_change_nothing(monkeypatch, recwarn, setting, warns):
    monkeypatch.setattr(planning_networks, "onednn_bf16_path", lambda: False)
    monkeypatch.setattr(criticpi2, "check_bf16_training", lambda value, device: None)  # any torch
    CriticPI2("MlpPolicy", "Pendulum-v1", bf16_training=setting, seed=0, **FAST)
    messages = [str(w.message) for w in recwarn if "bf16_training=True changes nothing" in str(w.message)]
    assert len(messages) == (1 if warns else 0)


@needs_flag
def test_the_probe_tells_whether_onednn_rounds():
    # Another product than the probe's: within float32's rounding where the probe says float32, and off by
    # about bfloat16's (~1e-3) where it says the inputs are rounded.
    generator = th.Generator().manual_seed(1)
    x, w = th.randn(200, 512, generator=generator), th.randn(384, 512, generator=generator)
    with th.no_grad():
        reference = th.nn.functional.linear(x.double(), w.double()).float()
        with bf16_matmul():
            product = th.nn.functional.linear(x, w)
    error = ((product - reference).abs().max() / reference.abs().max()).item()
    assert error < 1e-5 if onednn_keeps_float32() else error > 1e-4


def test_it_is_refused_where_torch_lacks_the_flag(monkeypatch):
    monkeypatch.setattr(planning_networks, "bf16_supported", lambda: False)
    with pytest.raises(ValueError, match=r"bf16_training=True needs torch >= 2\.9"):
        CriticPI2("MlpPolicy", "NoSuchEnv-v0", bf16_training=True)
