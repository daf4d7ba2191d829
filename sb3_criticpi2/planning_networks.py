"""
Inference-only views of the policy's networks for the planner, with the normalisers folded into the weights.

The planner calls the dynamics, actor and critic ``M x n`` times per env step on small batches, where
per-op overhead is a large share of the cost on a CPU. Folding ``(x - mean) / std`` into the first
layer and the delta de-normalisation into the last layer, and splitting the dynamics' first layer
into state and action parts (no concatenation), removes four tensor ops from every call while
computing the same function (tested against the modules).
"""

import functools
from collections.abc import Callable

import torch as th
from torch import nn
from torch.nn import functional as F

Layers = list[tuple[th.Tensor, th.Tensor]]  # (weight^T, bias) per linear layer

# In place where torch has it: every activation here overwrites a fresh ``addmm`` output, so no
# second activation block is allocated per layer (about 1 % of planning with 16 envs on an idle core).
ACTIVATIONS: dict[type[nn.Module], Callable[[th.Tensor], th.Tensor]] = {
    nn.SiLU: functools.partial(F.silu, inplace=True),
    nn.ReLU: F.relu_,
    nn.Tanh: th.tanh_,
    nn.ELU: F.elu_,
    nn.GELU: F.gelu,
    nn.LeakyReLU: F.leaky_relu_,
}


def _layers(net: nn.Sequential) -> tuple[Layers, Callable[[th.Tensor], th.Tensor]]:
    linears = [m for m in net if isinstance(m, nn.Linear)]
    acts = {type(m) for m in net if not isinstance(m, nn.Linear)}
    if len(acts) > 1:
        raise ValueError(f"One activation type per network is supported, got {acts}")
    act_type = acts.pop() if acts else nn.Identity
    act = ACTIVATIONS.get(act_type) or act_type()
    return [(lin.weight.t(), lin.bias) for lin in linears], act


def _fold_input(weight_t: th.Tensor, bias: th.Tensor, mean: th.Tensor, std: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    # W ((x - m) / s) + b = (W / s) x + (b - (W / s) m); weight_t is W^T with shape (in, out).
    scaled = weight_t / std.unsqueeze(1)
    return scaled, bias - mean @ scaled


def _hidden(x: th.Tensor, layers: Layers, act: Callable[[th.Tensor], th.Tensor]) -> th.Tensor:
    for weight_t, bias in layers:
        x = act(th.addmm(bias, x, weight_t))
    return x


class PlanningNetworks:
    """
    Folded copies of dynamics, actor and critic, built from the current weights.

    Build one per planning call (it reads the weights and statistics as they are then).

    :param dynamics: the policy's ``DynamicsModel``
    :param actor: the policy's ``Actor``
    :param critic: the policy's ``ValueCritic``
    """

    def __init__(self, dynamics: nn.Module, actor: nn.Module, critic: nn.Module):
        obs_mean, obs_std = dynamics.obs_normalizer.mean, dynamics.obs_normalizer.std
        obs_dim = obs_mean.shape[0]

        layers, self._dyn_act = _layers(dynamics.net)
        (w0, b0), *rest = layers
        self._dyn_state_w, self._dyn_b0 = _fold_input(w0[:obs_dim], b0, obs_mean, obs_std)
        self._dyn_action_w = w0[obs_dim:]  # (act_dim, hidden)
        *self._dyn_hidden, (w_out, b_out) = rest
        d_mean, d_std = dynamics.delta_normalizer.mean, dynamics.delta_normalizer.std
        # s' = s + d_mean + d_std * (h W + b) = s + h (W d_std) + (b d_std + d_mean)
        self._dyn_out_w, self._dyn_out_b = w_out * d_std, b_out * d_std + d_mean
        self._state_low, self._state_high = dynamics.state_bounds.low, dynamics.state_bounds.high
        self._value_low, self._value_high = critic.value_bounds.low, critic.value_bounds.high
        # Infinite bounds (the defaults) clip nothing: skip the op.
        self._clip_states = bool(th.isfinite(self._state_low).any() or th.isfinite(self._state_high).any())
        self._clip_values = bool(th.isfinite(self._value_low).any() or th.isfinite(self._value_high).any())

        self._actor = self._fold_head(actor.net, obs_mean, obs_std)
        self._critic = self._fold_head(critic.net, obs_mean, obs_std)

    @staticmethod
    def _fold_head(net: nn.Sequential, mean: th.Tensor, std: th.Tensor):
        layers, act = _layers(net)
        (w0, b0), *rest = layers
        *hidden, out = rest
        return _fold_input(w0, b0, mean, std), hidden, out, act

    @staticmethod
    def _run_head(head, x: th.Tensor) -> th.Tensor:
        (w0, b0), hidden, (w_out, b_out), act = head
        return th.addmm(b_out, _hidden(act(th.addmm(b0, x, w0)), hidden, act), w_out)

    def dynamics(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """:return: predicted next observation, (N, obs_dim)."""
        pre = th.addmm(th.addmm(self._dyn_b0, obs, self._dyn_state_w), action, self._dyn_action_w)
        h = _hidden(self._dyn_act(pre), self._dyn_hidden, self._dyn_act)
        next_obs = th.addmm(self._dyn_out_b, h, self._dyn_out_w).add_(obs)
        return th.clamp(next_obs, self._state_low, self._state_high) if self._clip_states else next_obs

    def actor(self, obs: th.Tensor) -> th.Tensor:
        """:return: the actor's mean action, (N, act_dim)."""
        return th.tanh(self._run_head(self._actor, obs))

    def value(self, obs: th.Tensor) -> th.Tensor:
        """:return: ``V(s)`` within the value bounds, (N,)."""
        value = self._run_head(self._critic, obs)
        return (th.clamp(value, self._value_low, self._value_high) if self._clip_values else value).squeeze(-1)
