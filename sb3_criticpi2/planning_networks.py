"""
Inference-only views of the policy's networks for the planner, with the normalisers folded into the weights.

The planner calls the dynamics, actor and critic ``M x n`` times per env step on small batches, where
per-op overhead is a large share of the cost on a CPU. Folding ``(x - mean) / std`` into the first
layer and the delta de-normalisation into the last layer removes four tensor ops from every call
while computing the same function (tested against the modules).

Batches of at least ``FEATURE_MAJOR_MIN_SAMPLES`` samples are computed feature-major, ``h' = W h + b`` on
``(features, N)`` blocks, and handed back as transposed views: MKL's GEMM runs 8-17 % faster on
that layout for the hidden layers at 32-512 samples and about twice as fast for the narrow output
layers (one core, AVX-512), while for a few samples (one env's last iterations) the sample-major
``h' = h W^T + b`` is faster.
"""

import functools
from collections.abc import Callable
from typing import NamedTuple

import torch as th
from torch import nn
from torch.nn import functional as F

# Batches of at least this many samples run feature-major (the hidden layers' crossover lies between 24 and 32).
FEATURE_MAJOR_MIN_SAMPLES = 32

# In place where torch has it: every activation here overwrites a fresh ``addmm`` output, so no
# second activation block is allocated per layer (about 1 % of planning with 16 envs on an idle core).
ACTIVATIONS: dict[type[nn.Module], Callable[[th.Tensor], th.Tensor]] = {
    nn.SiLU: functools.partial(F.silu, inplace=True),
    nn.ReLU: F.relu_,
    nn.Tanh: th.tanh_,
    nn.ELU: F.elu_,
    nn.GELU: F.gelu,
    nn.LeakyReLU: F.leaky_relu_,
    nn.Hardswish: functools.partial(F.hardswish, inplace=True),
}


class Linear(NamedTuple):
    """One linear layer in both layouts (views of the same numbers where the module's weight is used as is)."""

    weight: th.Tensor  # (out, in): feature-major, W h
    weight_t: th.Tensor  # (in, out): sample-major, h W^T
    bias: th.Tensor  # (out,)
    bias_column: th.Tensor  # (out, 1)

    @classmethod
    def of(cls, weight: th.Tensor, bias: th.Tensor) -> "Linear":
        """
        :param weight: (out, in)
        :param bias: (out,)
        :return: the layer with both layouts
        """
        return cls(weight, weight.t(), bias, bias.unsqueeze(1))

    def __call__(self, x: th.Tensor, columns: bool) -> th.Tensor:
        """
        :param x: (in, N) if ``columns`` (feature-major, samples as columns), else (N, in)
        :param columns: the layout of ``x`` and of the result
        :return: ``W x + b``, (out, N), or ``x W^T + b``, (N, out)
        """
        if columns:
            return th.addmm(self.bias_column, self.weight, x)
        return th.addmm(self.bias, x, self.weight_t)


def _layers(
    net: nn.Sequential, obs_mean: th.Tensor, obs_std: th.Tensor
) -> tuple[list[Linear], Callable[[th.Tensor], th.Tensor]]:
    """:return: the linear layers, the observation normaliser folded into the first, and the activation."""
    linears = [m for m in net if isinstance(m, nn.Linear)]
    acts = {type(m) for m in net if not isinstance(m, nn.Linear)}
    if len(acts) > 1:
        raise ValueError(f"One activation type per network is supported, got {acts}")
    act_type = acts.pop() if acts else nn.Identity
    act = ACTIVATIONS.get(act_type) or act_type()
    layers = [Linear.of(lin.weight, lin.bias) for lin in linears]
    layers[0] = _fold_input(layers[0], obs_mean, obs_std)  # every input starts with s (the dynamics': [s, a])
    return layers, act


def _fold_input(layer: Linear, mean: th.Tensor, std: th.Tensor) -> Linear:
    # W ((x - m) / s) + b = (W / s) x + (b - (W / s) m), over the first len(mean) inputs.
    scale = th.ones_like(layer.weight[0])  # (in,)
    shift = th.zeros_like(layer.weight[0])
    scale[: len(std)], shift[: len(mean)] = 1.0 / std, mean
    weight = layer.weight * scale  # (out, in)
    return Linear.of(weight.contiguous(), layer.bias - weight @ shift)


def _run(x: th.Tensor, layers: list[Linear], act: Callable[[th.Tensor], th.Tensor], columns: bool) -> th.Tensor:
    """An MLP: activation after every layer but the last."""
    *hidden, out = layers
    for layer in hidden:
        x = act(layer(x, columns))
    return out(x, columns)


class PlanningNetworks:
    """
    Folded copies of dynamics, actor and critic, built from the current weights.

    Every method takes and returns sample-major ``(N, dim)`` tensors; the feature-major path returns
    transposed views of ``(dim, N)`` blocks, which the next call reads without a copy.

    :param dynamics: the policy's ``DynamicsModel``
    :param actor: the policy's ``Actor``
    :param critic: the policy's ``ValueCritic``
    """

    def __init__(self, dynamics: nn.Module, actor: nn.Module, critic: nn.Module):
        obs_mean, obs_std = dynamics.obs_normalizer.mean, dynamics.obs_normalizer.std

        self._dyn, self._dyn_act = _layers(dynamics.net, obs_mean, obs_std)
        d_mean, d_std = dynamics.delta_normalizer.mean, dynamics.delta_normalizer.std
        # s' = s + d_mean + d_std * (W h + b) = s + (d_std W) h + (d_std b + d_mean)
        out = self._dyn[-1]
        self._dyn[-1] = Linear.of((out.weight * d_std.unsqueeze(1)).contiguous(), out.bias * d_std + d_mean)
        low, high = dynamics.state_bounds.low, dynamics.state_bounds.high
        self._state_bounds = {False: (low, high), True: (low.unsqueeze(1), high.unsqueeze(1))}
        self._value_low, self._value_high = critic.value_bounds.low, critic.value_bounds.high
        # Infinite bounds (the defaults) clip nothing: skip the op.
        self._clip_states = bool(th.isfinite(low).any() or th.isfinite(high).any())
        self._clip_values = bool(th.isfinite(self._value_low).any() or th.isfinite(self._value_high).any())

        self._actor, self._actor_act = _layers(actor.net, obs_mean, obs_std)
        self._critic, self._critic_act = _layers(critic.net, obs_mean, obs_std)

    def dynamics(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """:return: predicted next observation, (N, obs_dim)."""
        columns = obs.shape[0] >= FEATURE_MAJOR_MIN_SAMPLES
        if columns:
            obs, action = obs.t(), action.t()  # (obs_dim, N), (act_dim, N)
        x = th.cat([obs, action], dim=0 if columns else 1)  # (in, N) or (N, in)
        next_obs = _run(x, self._dyn, self._dyn_act, columns).add_(obs)
        if self._clip_states:
            next_obs = th.clamp(next_obs, *self._state_bounds[columns])
        return next_obs.t() if columns else next_obs

    def actor(self, obs: th.Tensor) -> th.Tensor:
        """:return: the actor's mean action, (N, act_dim)."""
        columns = obs.shape[0] >= FEATURE_MAJOR_MIN_SAMPLES
        mean = th.tanh_(_run(obs.t() if columns else obs, self._actor, self._actor_act, columns))
        return mean.t() if columns else mean

    def value(self, obs: th.Tensor) -> th.Tensor:
        """:return: ``V(s)`` within the value bounds, (N,)."""
        columns = obs.shape[0] >= FEATURE_MAJOR_MIN_SAMPLES
        value = _run(obs.t() if columns else obs, self._critic, self._critic_act, columns).view(-1)
        return th.clamp(value, self._value_low, self._value_high) if self._clip_values else value
