"""
Temporally correlated ("colored") exploration noise: Gaussian noise with a power spectrum ``1 / f^beta``.

``beta = 0`` is white noise (independent steps), ``beta = 1`` pink noise, ``beta = 2`` red (Brownian) noise.
Eberhard et al. (ICLR 2023, "Pink Noise Is All You Need") found pink noise a better default than white
for off-policy continuous control; iCEM (Pinneri et al., CoRL 2020) samples model-based plans with it.

Each env and action dimension draws a sequence of ``length`` steps at once, with unit variance at every
step (Timmer & Koenig 1995, as the ``colorednoise`` package draws it), from the caller's torch
generator, so the stream follows the model's seed. A sequence restarts when its episode ends or it is used up.
"""

import math

import torch as th


def colored_sequences(
    beta: float, n_sequences: int, length: int, generator: th.Generator | None, device: th.device | str = "cpu"
) -> th.Tensor:
    """
    Draw Gaussian sequences with power spectrum ``1 / f^beta``, scaled to unit variance.

    :param beta: the spectrum's exponent (0: white, 1: pink, 2: red)
    :param n_sequences: number of independent sequences
    :param length: steps per sequence (at least 2)
    :param generator: torch generator to draw from
    :param device: device of the result
    :return: (n_sequences, length)
    """
    if length < 2:
        raise ValueError(f"colored noise needs sequences of at least 2 steps, got {length}")
    freqs = th.fft.rfftfreq(length, device=device, dtype=th.float64)  # (F,), F = length // 2 + 1
    # The lowest frequency is 1 / length: the zero-frequency bin gets its amplitude (as colorednoise's fmin = 0).
    scale = freqs.clamp_min(1.0 / length).pow(-beta / 2.0)  # (F,)
    # Theoretical std of the sequence, for unit variance (colorednoise.powerlaw_psd_gaussian).
    w = scale[1:].clone()
    if length % 2 == 0:
        w[-1] *= 0.5
    sigma = 2.0 * math.sqrt(float((w**2).sum())) / length
    real = th.randn(n_sequences, freqs.numel(), generator=generator, dtype=th.float64, device=device) * scale
    imag = th.randn(n_sequences, freqs.numel(), generator=generator, dtype=th.float64, device=device) * scale
    if length % 2 == 0:  # the Nyquist bin of a real signal is real
        imag[:, -1] = 0.0
        real[:, -1] *= math.sqrt(2.0)
    imag[:, 0] = 0.0  # the mean is real
    real[:, 0] *= math.sqrt(2.0)
    return (th.fft.irfft(th.complex(real, imag), n=length, dim=-1) / sigma).float()  # (n_sequences, length)


class ColoredNoise:
    """
    Unit-variance colored noise for ``n_envs`` envs with ``act_dim`` action dimensions, one step at a time.

    :param beta: the spectrum's exponent (0: white, 1: pink, 2: red)
    :param n_envs: number of envs
    :param act_dim: action dimensions
    :param length: steps per drawn sequence (the episode limit, where there is one)
    """

    def __init__(self, beta: float, n_envs: int, act_dim: int, length: int) -> None:
        self.beta = beta
        self.n_envs = n_envs
        self.act_dim = act_dim
        self.length = length
        self._sequences: th.Tensor | None = None  # (n_envs, act_dim, length)
        self._position = [0] * n_envs

    def sample(self, generator: th.Generator | None, device: th.device | str = "cpu") -> th.Tensor:
        """
        :param generator: torch generator for new sequences
        :param device: device of the noise
        :return: the next step's noise of every env, (n_envs, act_dim)
        """
        if self._sequences is None or self._sequences.device != th.device(device):
            self._sequences = th.empty(self.n_envs, self.act_dim, self.length, device=device)
            self._position = [self.length] * self.n_envs
        for env in range(self.n_envs):
            if self._position[env] >= self.length:
                self._sequences[env] = colored_sequences(self.beta, self.act_dim, self.length, generator, device)
                self._position[env] = 0
        index = th.tensor(self._position, device=device)
        step = self._sequences[th.arange(self.n_envs, device=device), :, index]  # (n_envs, act_dim)
        self._position = [p + 1 for p in self._position]
        return step

    def reset(self, env: int) -> None:
        """
        Start a new sequence for ``env`` at its next step (call it where its episode ends).

        :param env: env index
        """
        self._position[env] = self.length
