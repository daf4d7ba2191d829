import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_criticpi2 import CriticPI2, planning_networks, policies
from sb3_criticpi2.planning_networks import (
    BF16_MIN_SAMPLES,
    FEATURE_MAJOR_MIN_SAMPLES,
    PlanningNetworks,
    amx_available,
    bf16_supported,
)
from sb3_criticpi2.policies import CriticPI2Policy


@pytest.mark.parametrize(
    "act_dim,net_arch,activation",
    [
        (1, [32, 32], th.nn.SiLU),
        (3, [16], th.nn.ReLU),
        (2, [8, 8, 8], th.nn.Tanh),
        (1, [16, 16], th.nn.ELU),
        (1, [16, 16], th.nn.LeakyReLU),
        (1, [16, 16], th.nn.GELU),
        (1, [16, 16], th.nn.Hardswish),
        (1, [16, 16], th.nn.Softplus),  # no in-place form in torch: computed, then written over its input
        (1, dict(dynamics=[32, 32], actor=[8], critic=[16, 4]), th.nn.SiLU),
    ],
)
@pytest.mark.parametrize("n", [5, 64])  # below and above FEATURE_MAJOR_MIN_SAMPLES: both layouts
def test_folded_networks_compute_the_modules(act_dim, net_arch, activation, n):
    assert (n >= FEATURE_MAJOR_MIN_SAMPLES) == (n == 64)
    obs_space = spaces.Box(-10, 10, (5,))
    act_space = spaces.Box(-2, 2, (act_dim,))
    policy = CriticPI2Policy(obs_space, act_space, lambda _: 1e-3, net_arch=net_arch, activation_fn=activation)
    gen = th.Generator().manual_seed(0)
    data = th.randn(500, 5, generator=gen) * 3 + 1
    policy.obs_normalizer.update(data)
    policy.dynamics.delta_normalizer.update(th.randn(500, 5, generator=gen) * 0.1 + 0.02)
    policy.dynamics.state_bounds.set(th.full((5,), -4.0), th.full((5,), 4.0))
    policy.value_bounds.set(-0.05, 0.05)
    obs = th.randn(n, 5, generator=gen) * 3
    action = th.rand(n, act_dim, generator=gen) * 2 - 1
    with th.inference_mode():
        nets = PlanningNetworks(policy.dynamics, policy.actor, policy.critic)
        th.testing.assert_close(nets.dynamics(obs, action), policy.dynamics(obs, action), rtol=1e-5, atol=1e-5)
        th.testing.assert_close(nets.actor(obs), policy.actor(obs), rtol=1e-5, atol=1e-5)
        th.testing.assert_close(nets.value(obs), policy.critic.bounded(obs), rtol=1e-5, atol=1e-5)
        # A rollout feeds each output back in (transposed views on the feature-major path).
        state, expected = obs, obs
        for _ in range(3):
            state = nets.dynamics(state, nets.actor(state))
            expected = policy.dynamics(expected, policy.actor(expected))
            assert state.shape == (n, 5)
        th.testing.assert_close(state, expected, rtol=1e-4, atol=1e-4)
        th.testing.assert_close(nets.value(state), policy.critic.bounded(expected), rtol=1e-4, atol=1e-4)
        # The bounds bind: imagined states and values stay in the box.
        assert nets.dynamics(obs * 10, action).abs().max() <= 4.0
        assert nets.value(obs * 10).abs().max() <= 0.05


def test_reused_blocks_never_change_a_returned_output():
    # The feature-major hidden layers write into blocks that every call shares; what a call returns
    # must survive later calls of any network, of any batch size, with or without inference mode.
    obs_space, act_space = spaces.Box(-10, 10, (5,)), spaces.Box(-2, 2, (1,))
    policy = CriticPI2Policy(
        obs_space, act_space, lambda _: 1e-3, net_arch=dict(dynamics=[32, 32], actor=[32], critic=[16, 16])
    )
    gen = th.Generator().manual_seed(2)
    obs, wide = th.randn(64, 5, generator=gen), th.randn(96, 5, generator=gen)
    action = th.rand(64, 1, generator=gen) * 2 - 1
    with th.no_grad():
        nets = PlanningNetworks(policy.dynamics, policy.actor, policy.critic)
        expected = (policy.dynamics(obs, action), policy.actor(obs), policy.critic.bounded(obs))
        kept = (nets.dynamics(obs, action), nets.actor(obs), nets.value(obs))
        nets.dynamics(wide, nets.actor(wide)), nets.value(wide), nets.dynamics(obs, -action)
    with th.inference_mode():
        nets.dynamics(obs, nets.actor(obs)), nets.value(obs * 2)
        again = (nets.dynamics(obs, action), nets.actor(obs), nets.value(obs))
    for out, want, repeat in zip(kept, expected, again, strict=True):
        th.testing.assert_close(out, want, rtol=1e-5, atol=1e-5)
        th.testing.assert_close(repeat, want, rtol=1e-5, atol=1e-5)


def test_folded_networks_follow_every_change_of_the_weights():
    obs_space = spaces.Box(-10, 10, (5,))
    act_space = spaces.Box(-2, 2, (1,))
    policy = CriticPI2Policy(obs_space, act_space, lambda _: 1e-3, net_arch=[16, 16])
    other = CriticPI2Policy(obs_space, act_space, lambda _: 1e-3, net_arch=[16, 16])
    obs = th.randn(8, 5, generator=th.Generator().manual_seed(1))
    first = policy.planning_networks()
    assert policy.planning_networks() is first  # no change: reused

    def actor_out():
        with th.inference_mode():
            return policy.planning_networks().actor(obs)

    # load_state_dict (what SB3's load and set_parameters do) copies in place.
    policy.load_state_dict(other.state_dict())
    with th.inference_mode():
        th.testing.assert_close(actor_out(), other.actor(obs))
    # An optimiser step.
    before = actor_out()
    policy.optimizer.zero_grad()
    policy.actor(obs).sum().backward()
    policy.optimizer.step()
    with th.inference_mode():
        th.testing.assert_close(actor_out(), policy.actor(obs))
    assert not th.allclose(actor_out(), before)
    # A normaliser statistic.
    policy.obs_normalizer.update(th.randn(100, 5) * 4)
    with th.inference_mode():
        th.testing.assert_close(actor_out(), policy.actor(obs))
        th.testing.assert_close(policy.planning_networks().value(obs), policy.critic.bounded(obs))


def test_net_arch_by_network():
    obs_space, act_space = spaces.Box(-10, 10, (5,)), spaces.Box(-2, 2, (1,))
    policy = CriticPI2Policy(obs_space, act_space, lambda _: 1e-3, net_arch=dict(actor=[8], critic=[16, 4]))
    assert [m.out_features for m in policy.actor.net if isinstance(m, th.nn.Linear)] == [8, 1]
    assert [m.out_features for m in policy.critic_target.net if isinstance(m, th.nn.Linear)] == [16, 4, 1]
    assert [m.out_features for m in policy.dynamics.net if isinstance(m, th.nn.Linear)] == [256, 256, 5]
    with pytest.raises(ValueError, match="unknown networks \\['critics'\\]"):
        CriticPI2Policy(obs_space, act_space, lambda _: 1e-3, net_arch=dict(critics=[8]))
    with pytest.raises(ValueError, match="net_arch of the actor"):
        CriticPI2Policy(obs_space, act_space, lambda _: 1e-3, net_arch=dict(actor=[]))


def _fitted_policy(net_arch, **kwargs) -> CriticPI2Policy:
    policy = CriticPI2Policy(spaces.Box(-10, 10, (5,)), spaces.Box(-2, 2, (1,)), lambda _: 1e-3, net_arch=net_arch, **kwargs)
    gen = th.Generator().manual_seed(0)
    policy.obs_normalizer.update(th.randn(500, 5, generator=gen) * 3 + 1)
    policy.dynamics.delta_normalizer.update(th.randn(500, 5, generator=gen) * 0.1 + 0.02)
    return policy


@pytest.mark.skipif(not bf16_supported(), reason="bfloat16 GEMM inputs need torch >= 2.9")
def test_bf16_hidden_gemms_stay_close_to_float32_and_leave_small_batches_alone():
    policy = _fitted_policy([64, 64, 64])  # two hidden-to-hidden layers
    gen = th.Generator().manual_seed(1)
    obs = th.randn(BF16_MIN_SAMPLES, 5, generator=gen) * 3
    action = th.rand(BF16_MIN_SAMPLES, 1, generator=gen) * 2 - 1
    precision = th.backends.mkldnn.matmul.fp32_precision
    with th.inference_mode():
        exact = PlanningNetworks(policy.dynamics, policy.actor, policy.critic)
        rounded = PlanningNetworks(policy.dynamics, policy.actor, policy.critic, bf16=True)
        outputs = {
            "delta": (exact.dynamics(obs, action) - obs, rounded.dynamics(obs, action) - obs),
            "actor": (exact.actor(obs), rounded.actor(obs)),
            "value": (exact.value(obs), rounded.value(obs)),
        }
        for name, (want, got) in outputs.items():
            error = ((got - want).abs().max() / want.abs().max()).item()
            assert error < 1e-2, (name, error)  # bfloat16 inputs: ~2e-3 of the output's scale
            if amx_available():  # where oneDNN honours the flag, the rounding shows
                assert not th.equal(got, want), name
        # One sample fewer stays float32: bitwise the networks without the option (one env's planning).
        small, small_action = obs[:-1], action[:-1]
        assert th.equal(rounded.dynamics(small, small_action), exact.dynamics(small, small_action))
        assert th.equal(rounded.actor(small), exact.actor(small))
        assert th.equal(rounded.value(small), exact.value(small))
    # The process-wide oneDNN flag is set only around each product.
    assert th.backends.mkldnn.matmul.fp32_precision == precision


@pytest.mark.skipif(not bf16_supported(), reason="bfloat16 GEMM inputs need torch >= 2.9")
def test_bf16_flag_is_restored_when_a_product_fails():
    policy = _fitted_policy([64, 64])
    nets = PlanningNetworks(policy.dynamics, policy.actor, policy.critic, bf16=True)
    precision = th.backends.mkldnn.matmul.fp32_precision
    layer = nets._actor[1]
    with pytest.raises(RuntimeError):
        layer.rows_bf16(th.ones(3, BF16_MIN_SAMPLES), out=th.empty(64, BF16_MIN_SAMPLES))  # 3 rows, not 65
    assert th.backends.mkldnn.matmul.fp32_precision == precision


def test_bf16_planning_option(tmp_path):
    # None (the default) follows the CPU; the choice survives save/load; one env plans bitwise alike.
    auto = CriticPI2("MlpPolicy", "InvertedPendulum-v5", seed=0, policy_kwargs=dict(net_arch=[32, 32]))
    assert auto.policy.bf16_planning is None
    assert auto.policy.planning_networks().bf16 == amx_available()
    exact = CriticPI2("MlpPolicy", "InvertedPendulum-v5", seed=0, policy_kwargs=dict(net_arch=[32, 32], bf16_planning=False))
    assert not exact.policy.planning_networks().bf16
    exact.save(tmp_path / "exact")
    assert CriticPI2.load(tmp_path / "exact").policy.bf16_planning is False
    obs = np.stack([auto.observation_space.sample() for _ in range(3)])
    exact.policy.load_state_dict(auto.policy.state_dict())
    for one in obs:
        np.testing.assert_array_equal(auto.predict(one, deterministic=True)[0], exact.predict(one, deterministic=True)[0])
    # Assigning the attribute takes effect at the next plan (the networks are rebuilt for it).
    auto.policy.bf16_planning = not amx_available()
    assert auto.policy.planning_networks().bf16 == (not amx_available())
    for bad in ("yes", 1.0):
        with pytest.raises(ValueError, match="bf16_planning"):
            CriticPI2Policy(spaces.Box(-1, 1, (3,)), spaces.Box(-1, 1, (1,)), lambda _: 1e-3, bf16_planning=bad)
        with pytest.raises(ValueError, match="bf16_planning"):
            auto.policy.bf16_planning = bad
    assert auto.policy.bf16_planning == (not amx_available())  # a refused value changes nothing


@pytest.mark.parametrize("caller_flushes", [False, True])
def test_planning_flushes_denormals_and_gives_the_callers_setting_back(caller_flushes, monkeypatch):
    from sb3_criticpi2 import policies
    from sb3_criticpi2.planning_networks import denormals_flushed

    model = CriticPI2("MlpPolicy", "InvertedPendulum-v5", seed=0)
    obs = th.zeros(1, 4)
    inside = []
    real_plan = policies.plan

    def recording_plan(*args, **kwargs):
        inside.append(denormals_flushed())
        return real_plan(*args, **kwargs)

    monkeypatch.setattr(policies, "plan", recording_plan)
    th.set_flush_denormal(caller_flushes)
    try:
        model.policy.plan(obs)
        after = denormals_flushed()
    finally:
        th.set_flush_denormal(False)
    assert inside == [True] and after == caller_flushes


def test_flushing_denormals_leaves_a_plan_without_them_bitwise_alone():
    model = CriticPI2("MlpPolicy", "InvertedDoublePendulum-v5", seed=0)
    obs = th.as_tensor(np.random.default_rng(0).normal(size=(4, 9)), dtype=th.float32) * 0.1
    flushed = model.policy.plan(obs, deterministic=True).action
    from sb3_criticpi2 import planning_networks

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(planning_networks.th, "set_flush_denormal", lambda mode: False)  # planning without the flag
        plain = model.policy.plan(obs, deterministic=True).action
    assert th.equal(flushed, plain)


def test_bf16_planning_true_warns_where_it_would_change_nothing(monkeypatch, recwarn):
    # Without torch's oneDNN path (AVX2 only) the flag leaves MKL's products: True says so instead of
    # passing silently; None and False do not warn.
    monkeypatch.setattr(planning_networks, "onednn_bf16_path", lambda: False)
    monkeypatch.setattr(policies, "check_bf16_supported", lambda what: None)  # any torch
    space = spaces.Box(-1, 1, (3,)), spaces.Box(-1, 1, (1,))
    for value in (None, False):
        CriticPI2Policy(*space, lambda _: 1e-3, bf16_planning=value)
    assert not [w for w in recwarn if "bf16_planning=True changes nothing" in str(w.message)]
    with pytest.warns(UserWarning, match="bf16_planning=True changes nothing on this CPU"):
        CriticPI2Policy(*space, lambda _: 1e-3, bf16_planning=True)
