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
``h' = h W^T + b`` is faster. The feature-major blocks carry a last row of ones, so the bias is one
more column of the weight, ``h' = [W | b] [h; 1]``: ``addmm`` would first copy the bias over the
whole output block (about 5 % of a 256 x 256 layer at 128-512 samples).

With ``bf16`` set, the hidden-to-hidden GEMMs of batches of at least ``BF16_MIN_SAMPLES`` samples
round their inputs to bfloat16 inside oneDNN (``torch.backends.mkldnn.matmul.fp32_precision``),
accumulate and return float32; the first layer (the raw state) and the output layer stay float32.
On a CPU with AMX tiles such a 256 x 257 by 257 x N product runs 1.9x faster at N = 128 and 2.6x at
N = 512, with a relative error of ~2.4e-3 (random inputs).
"""

import contextlib
import functools
import warnings
from collections.abc import Callable, Iterator
from typing import NamedTuple

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_criticpi2.provenance import cpuinfo

# Batches of at least this many samples run feature-major (the hidden layers' crossover lies between 24 and 32).
FEATURE_MAJOR_MIN_SAMPLES = 32

# Hidden-to-hidden GEMMs of at least this many samples may take bfloat16 inputs (``bf16``). oneDNN rounds
# the weight again at every call: planning 4 envs (iterations of 128, 64 and 32 samples) took 0.705 ms
# per env with this threshold, 0.734 with 64 and 0.777 with 32 (float32: 0.704); 16 envs 0.373 (0.496).
BF16_MIN_SAMPLES = 128


def bf16_supported() -> bool:
    """:return: whether torch can round float32 GEMM inputs to bfloat16 (torch >= 2.9's oneDNN flag)."""
    return hasattr(getattr(th.backends.mkldnn, "matmul", None), "fp32_precision")


def check_bf16_supported(what: str = "bfloat16 planning") -> None:
    """
    :param what: what asked for it, for the message
    :raise ValueError: where torch cannot round float32 GEMM inputs to bfloat16
    """
    if not bf16_supported():
        raise ValueError(f"{what} needs torch >= 2.9 (torch.backends.mkldnn.matmul), this is {th.__version__}")


@contextlib.contextmanager
def bf16_matmul(enabled: bool = True) -> Iterator[None]:
    """
    Hand the float32 CPU matrix products inside the block to oneDNN with bfloat16 inputs allowed
    (``torch.backends.mkldnn.matmul.fp32_precision = "bf16"``; autograd's backward products too), and
    give the caller's setting back after it. With AMX tiles oneDNN rounds the inputs to bfloat16 and
    accumulates in float32; on a CPU without them (an AMD EPYC with AVX-512 BF16) it computes in
    float32, within 1e-6 of MKL's products; without AVX-512 either, torch keeps MKL's products
    (:func:`onednn_bf16_path`).

    :param enabled: False: a block that changes nothing
    :raise ValueError: where torch cannot round float32 GEMM inputs to bfloat16
    """
    if not enabled:
        yield
        return
    check_bf16_supported("bfloat16 matrix products")
    matmul = th.backends.mkldnn.matmul
    previous = matmul.fp32_precision
    matmul.fp32_precision = "bf16"
    try:
        yield
    finally:
        matmul.fp32_precision = previous


def onednn_bf16_path() -> bool:
    """
    :return: whether torch hands float32 CPU products to oneDNN under :func:`bf16_matmul` on this CPU
        (torch's own check, ``torch.ops.mkldnn._is_mkldnn_bf16_supported``: AVX-512 or AMX on x86).
        Where it does not (an AMD EPYC with AVX2 only), the flag leaves MKL's products, bit for bit.
    """
    if not bf16_supported():
        return False
    try:
        return bool(th.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a torch build without the check
        return False


def warn_without_onednn_path(what: str, keeps: str) -> None:
    """
    Warn that a setting asking for oneDNN's products changes nothing where torch keeps MKL's
    (:func:`onednn_bf16_path`), instead of passing silently.

    :param what: the setting, for the message (``"bf16_training=True"``)
    :param keeps: what keeps MKL's products, for the message (``"an update"``)
    """
    if not onednn_bf16_path():
        warnings.warn(
            f"{what} changes nothing on this CPU: torch hands float32 products to oneDNN only with AVX-512 or "
            f"AMX, so {keeps} keeps MKL's float32 products",
            stacklevel=3,
        )


@functools.cache
def onednn_keeps_float32() -> bool:
    """
    :return: whether oneDNN computes float32 products in float32 even with bfloat16 inputs allowed
        (:func:`bf16_matmul`): a fixed 64 x 256 by 256 x 256 product within 1e-5 (relative) of MKL's.
        Rounded inputs differ by about 1e-3; CPUs with AMX tiles round, an AMD EPYC with AVX-512 BF16
        does not (6e-7). Measured once per process.
    """
    if not bf16_supported():
        return False
    generator = th.Generator().manual_seed(0)
    x = th.randn(64, 256, generator=generator)
    w = th.randn(256, 256, generator=generator)
    with th.no_grad():
        reference = F.linear(x, w)
        with bf16_matmul():
            product = F.linear(x, w)
    return bool((product - reference).abs().max() <= 1e-5 * reference.abs().max())


def bf16_training_pays(device: th.device) -> bool:
    """
    What ``bf16_training="auto"`` resolves to: True on an AMD CPU where torch hands the products to
    oneDNN (:func:`onednn_bf16_path`) and oneDNN keeps the float32 math (:func:`onednn_keeps_float32`),
    so that only the kernels change. There MKL's float32 GEMM took about twice oneDNN's time for
    256-row layers and an update 19-36 % longer (an AMD EPYC with AVX-512 BF16, docs/benchmarks.md).
    False elsewhere: on a GPU; on a CPU without torch's oneDNN path (AVX2 only), where the flag would
    change nothing; on Intel CPUs, where MKL's kernels are its fastest (oneDNN's are unmeasured here);
    and wherever oneDNN would round to bfloat16.

    :param device: the device the networks train on
    """
    return device.type == "cpu" and cpuinfo("vendor_id") == "AuthenticAMD" and onednn_bf16_path() and onednn_keeps_float32()


def amx_available() -> bool:
    """:return: whether this CPU has AMX tiles (where bfloat16 GEMMs pay) and torch can use them for float32."""
    probe = getattr(th.cpu, "_is_amx_tile_supported", None)
    return bf16_supported() and bool(probe is not None and probe())


# In place: every activation overwrites a fresh layer output (the feature-major rows above the row
# of ones), so no second activation block is allocated per layer (about 1 % of planning with 16 envs).
# Any other activation (GELU, ...) is computed and written over its input (``_in_place``).
ACTIVATIONS: dict[type[nn.Module], Callable[[th.Tensor], th.Tensor]] = {
    nn.SiLU: functools.partial(F.silu, inplace=True),
    nn.ReLU: F.relu_,
    nn.Tanh: th.tanh_,
    nn.ELU: F.elu_,
    nn.LeakyReLU: F.leaky_relu_,
    nn.Hardswish: functools.partial(F.hardswish, inplace=True),
}


def denormals_flushed() -> bool:
    """:return: whether this thread's CPU flushes denormal floats to zero (``torch.set_flush_denormal``)"""
    return bool(np.float32(1e-39) * np.float32(1.0) == 0.0)  # 1e-39 is below float32's smallest normal


@contextlib.contextmanager
def flush_denormals() -> Iterator[None]:
    """
    Flush denormal floats to zero inside the block, and give the caller's setting back after it.

    Long imagined rollouts (MPC and PI2 with horizon 50) drive SiLU inputs far negative, where its
    outputs are denormal and each operation on them costs many cycles: MPC's trained model planned in
    111-117 ms per step, 82 ms with denormals flushed. Values that small change nothing a planner
    reads, and a rollout without denormals is bitwise the same either way.
    """
    previous = denormals_flushed()
    th.set_flush_denormal(True)
    try:
        yield
    finally:
        th.set_flush_denormal(previous)


def _in_place(module: nn.Module) -> Callable[[th.Tensor], th.Tensor]:
    """:return: the activation ``module`` computes, written over its input."""
    return lambda x: x.copy_(module(x))


class Linear(NamedTuple):
    """One linear layer in both layouts."""

    weight: th.Tensor  # (out, in)
    weight_t: th.Tensor  # (in, out): sample-major, h W^T, a view of ``weight``
    bias: th.Tensor  # (out,)
    weight_bias: th.Tensor  # (out, in + 1): feature-major, [W | b] [h; 1]

    @classmethod
    def of(cls, weight: th.Tensor, bias: th.Tensor) -> "Linear":
        """
        :param weight: (out, in)
        :param bias: (out,)
        :return: the layer with both layouts
        """
        return cls(weight, weight.t(), bias, th.cat([weight, bias.unsqueeze(1)], dim=1).contiguous())

    def rows(self, x: th.Tensor, out: th.Tensor | None = None) -> th.Tensor:
        """
        :param x: (in + 1, N), feature-major (samples as columns) with a last row of ones
        :param out: where to write the result, (out, N) (contiguous), or None for a new tensor
        :return: ``W x + b``, (out, N)
        """
        return th.mm(self.weight_bias, x) if out is None else th.mm(self.weight_bias, x, out=out)

    def rows_bf16(self, x: th.Tensor, out: th.Tensor) -> th.Tensor:
        """
        :meth:`rows` with the inputs rounded to bfloat16 (float32 accumulation and result; oneDNN).

        :param x: (in + 1, N), feature-major with a last row of ones
        :param out: where to write the result, (out, N) (contiguous)
        :return: ``out``
        """
        matmul = th.backends.mkldnn.matmul
        previous = matmul.fp32_precision
        matmul.fp32_precision = "bf16"  # read at the call: 0.3 us to set, restored at once
        try:
            return th.mm(self.weight_bias, x, out=out)
        finally:
            matmul.fp32_precision = previous

    def __call__(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: (N, in), sample-major
        :return: ``x W^T + b``, (N, out)
        """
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
    act = ACTIVATIONS.get(act_type) or _in_place(act_type())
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


def _run(
    x: th.Tensor,
    layers: list[Linear],
    act: Callable[[th.Tensor], th.Tensor],
    blocks: list[tuple[th.Tensor, th.Tensor]] | None = None,
    bf16: bool = False,
) -> th.Tensor:
    """
    An MLP: activation after every layer but the last.

    :param x: (in + 1, N) with a last row of ones if feature-major (``blocks`` given), else (N, in)
    :param blocks: feature-major: per hidden layer, the block for its output with its row of ones,
        (hidden + 1, N), and the view of its other rows; None: sample-major
    :param bf16: feature-major: the hidden-to-hidden layers take bfloat16 inputs (:meth:`Linear.rows_bf16`)
    :return: (out, N) if feature-major, else (N, out)
    """
    *hidden, out = layers
    if blocks is None:
        for layer in hidden:
            x = act(layer(x))
        return out(x)
    for i, (layer, (block, top)) in enumerate(zip(hidden, blocks, strict=True)):
        # In place, the row of ones untouched; the first layer reads the state itself: always float32.
        act(layer.rows_bf16(x, out=top) if bf16 and i > 0 else layer.rows(x, out=top))
        x = block
    return out.rows(x)  # a new tensor: the caller may keep it


class PlanningNetworks:
    """
    Folded copies of dynamics, actor and critic, built from the current weights.

    Every method takes and returns sample-major ``(N, dim)`` tensors; the feature-major path returns
    transposed views of ``(dim, N)`` blocks, which the next call reads without a copy.

    :param dynamics: the policy's ``DynamicsModel``
    :param actor: the policy's ``Actor``
    :param critic: the policy's ``ValueCritic``
    :param bf16: round the inputs of the hidden-to-hidden GEMMs of batches of at least
        ``BF16_MIN_SAMPLES`` samples to bfloat16 (see the module's docstring)
    """

    def __init__(self, dynamics: nn.Module, actor: nn.Module, critic: nn.Module, bf16: bool = False):
        if bf16:
            check_bf16_supported()
        self.bf16 = bf16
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
        self._blocks: dict[tuple[int, int, int, bool], tuple[th.Tensor, th.Tensor]] = {}  # (hidden, N, parity, inference)
        self._network_blocks: dict[tuple[int, int, bool], list[tuple[th.Tensor, th.Tensor]]] = {}  # (network, N, inference)
        self._ones: dict[tuple[int, bool], th.Tensor] = {}

    def _hidden_blocks(self, layers: list[Linear], n: int) -> list[tuple[th.Tensor, th.Tensor]]:
        """
        Reused feature-major blocks for the hidden layers' outputs, (hidden + 1, N), last rows ones.

        A hidden output is read only by the next layer, so the layers alternate between two blocks
        of each size, which all three networks share (fewer bytes to keep in cache).

        :param layers: a network's layers
        :param n: samples N
        :return: per hidden layer, the block and the view of its first ``hidden`` rows
        """
        key = (id(layers), n, th.is_inference_mode_enabled())  # an inference tensor only serves inference mode
        found = self._network_blocks.get(key)
        if found is None:
            found = self._network_blocks[key] = []
            for i, layer in enumerate(layers[:-1]):
                shared = (layer.weight.shape[0], n, i % 2, key[2])
                if shared not in self._blocks:
                    block = layer.weight.new_empty(layer.weight.shape[0] + 1, n)
                    block[-1] = 1.0
                    self._blocks[shared] = (block, block[:-1])
                found.append(self._blocks[shared])
        return found

    def _bf16_for(self, n: int) -> bool:
        """:return: whether a feature-major batch of ``n`` samples takes bfloat16 hidden inputs."""
        return self.bf16 and n >= BF16_MIN_SAMPLES

    def _with_ones(self, *blocks: th.Tensor) -> th.Tensor:
        """:return: feature-major blocks, (dim_i, N), stacked over a row of ones, (sum dim_i + 1, N)."""
        key = (blocks[0].shape[1], th.is_inference_mode_enabled())
        ones = self._ones.get(key)
        if ones is None:
            ones = self._ones[key] = blocks[0].new_ones(1, key[0])  # (1, N)
        return th.cat([*blocks, ones], dim=0)

    def dynamics(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """:return: predicted next observation, (N, obs_dim)."""
        n = obs.shape[0]
        columns = n >= FEATURE_MAJOR_MIN_SAMPLES
        if columns:
            obs = obs.t()  # (obs_dim, N)
            x = self._with_ones(obs, action.t())  # (obs_dim + act_dim + 1, N)
            blocks = self._hidden_blocks(self._dyn, n)
        else:
            x, blocks = th.cat([obs, action], dim=1), None  # (N, obs_dim + act_dim)
        next_obs = _run(x, self._dyn, self._dyn_act, blocks, self._bf16_for(n)).add_(obs)
        if self._clip_states:
            next_obs = th.clamp(next_obs, *self._state_bounds[columns])
        return next_obs.t() if columns else next_obs

    def _state_mlp(self, obs: th.Tensor, layers: list[Linear], act: Callable[[th.Tensor], th.Tensor]) -> th.Tensor:
        """:return: an MLP of the state, (dim, N) feature-major for N >= ``FEATURE_MAJOR_MIN_SAMPLES``, else (N, dim)."""
        n = obs.shape[0]
        if n >= FEATURE_MAJOR_MIN_SAMPLES:
            return _run(self._with_ones(obs.t()), layers, act, self._hidden_blocks(layers, n), self._bf16_for(n))
        return _run(obs, layers, act)

    def actor(self, obs: th.Tensor) -> th.Tensor:
        """:return: the actor's mean action, (N, act_dim)."""
        mean = th.tanh_(self._state_mlp(obs, self._actor, self._actor_act))
        return mean.t() if obs.shape[0] >= FEATURE_MAJOR_MIN_SAMPLES else mean

    def value(self, obs: th.Tensor) -> th.Tensor:
        """:return: ``V(s)`` within the value bounds, (N,)."""
        value = self._state_mlp(obs, self._critic, self._critic_act).view(-1)  # (1, N) or (N, 1) -> (N,)
        return th.clamp(value, self._value_low, self._value_high) if self._clip_values else value
