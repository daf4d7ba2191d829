import pytest
import torch as th
from gymnasium import spaces

from sb3_criticpi2.planning_networks import PlanningNetworks
from sb3_criticpi2.policies import CriticPI2Policy


@pytest.mark.parametrize(
    "act_dim,net_arch,activation", [(1, [32, 32], th.nn.SiLU), (3, [16], th.nn.ReLU), (2, [8, 8, 8], th.nn.Tanh)]
)
def test_folded_networks_compute_the_modules(act_dim, net_arch, activation):
    obs_space = spaces.Box(-10, 10, (5,))
    act_space = spaces.Box(-2, 2, (act_dim,))
    policy = CriticPI2Policy(obs_space, act_space, lambda _: 1e-3, net_arch=net_arch, activation_fn=activation)
    gen = th.Generator().manual_seed(0)
    data = th.randn(500, 5, generator=gen) * 3 + 1
    policy.obs_normalizer.update(data)
    policy.dynamics.delta_normalizer.update(th.randn(500, 5, generator=gen) * 0.1 + 0.02)
    policy.dynamics.state_bounds.set(th.full((5,), -4.0), th.full((5,), 4.0))
    policy.value_bounds.set(-0.05, 0.05)
    obs = th.randn(64, 5, generator=gen) * 3
    action = th.rand(64, act_dim, generator=gen) * 2 - 1
    with th.inference_mode():
        nets = PlanningNetworks(policy.dynamics, policy.actor, policy.critic)
        th.testing.assert_close(nets.dynamics(obs, action), policy.dynamics(obs, action), rtol=1e-5, atol=1e-5)
        th.testing.assert_close(nets.actor(obs), policy.actor(obs), rtol=1e-5, atol=1e-5)
        th.testing.assert_close(nets.value(obs), policy.critic.bounded(obs), rtol=1e-5, atol=1e-5)
        # The bounds bind: imagined states and values stay in the box.
        assert nets.dynamics(obs * 10, action).abs().max() <= 4.0
        assert nets.value(obs * 10).abs().max() <= 0.05
