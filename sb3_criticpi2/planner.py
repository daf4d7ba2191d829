"""
The PI2 planner with critic-assisted scoring and greedy keep-best (paper Sec. IV-C, eqs. 5-9, 13, 14).

One core serves Critic PI2 and the planning baselines; they differ only in :class:`PlannerConfig`:

- Critic PI2: perturb the first action around the actor, continue with the actor for ``horizon``
  steps, score with the n-step TD return plus ``V`` (eq. 13), keep the best candidate seen.
- PI2: perturb open-loop action sequences over the whole horizon, Monte Carlo score (eq. 14).
- Random shooting MPC: uniform sequences, one iteration, best sequence's first action.
"""

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import torch as th

StateFn = Callable[[th.Tensor], th.Tensor]
TransitionFn = Callable[[th.Tensor, th.Tensor], th.Tensor]
# (s, a, s') -> (reward (N,), terminated (N,) bool)
OutcomeFn = Callable[[th.Tensor, th.Tensor, th.Tensor], tuple[th.Tensor, th.Tensor]]


@dataclass(frozen=True)
class PlannerConfig:
    """
    Settings of the planner.

    :param n_samples: K, candidates per env in the first iteration (the current mean is always one of them)
    :param n_iterations: M, PI2 iterations per env step
    :param horizon: imagined steps: ``n`` of the n-step TD score, or ``H`` of Monte Carlo scoring
    :param temperature: lambda of the path-integral weights ``softmax(-S / lambda)`` (eq. 7)
    :param init_std: sampling std of the first iteration, in the normalised action box [-1, 1]
    :param std_decay: factor applied to the std after each iteration
    :param sample_decay: factor applied to the number of candidates after each iteration,
        ``K_m = min(K, max(2, round(K * sample_decay^m)))``: with ``sample_decay = std_decay`` the candidates
        keep their density per unit of a one-dimensional action as the search interval shrinks
    :param greedy: return the best candidate seen over all iterations instead of the final mean
    :param use_critic: bootstrap the score with ``V`` after ``horizon`` steps (eq. 13); else Monte Carlo (eq. 14)
    :param open_loop: perturb and optimise the whole action sequence (PI2); else only the first
        action, later ones coming from the actor ("K trajectories with K actors")
    :param sampling: ``"gaussian"`` around the mean, or ``"uniform"`` over the action box (random shooting)
    """

    n_samples: int = 32
    n_iterations: int = 3
    horizon: int = 3
    temperature: float = 0.1
    init_std: float = 0.5
    std_decay: float = 0.5
    sample_decay: float = 0.5
    greedy: bool = False
    use_critic: bool = True
    open_loop: bool = False
    sampling: str = "gaussian"

    def __post_init__(self) -> None:
        for name in ("n_samples", "n_iterations", "horizon"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"PlannerConfig.{name} must be an integer >= 1, got {value!r}")
        if not self.temperature > 0:
            raise ValueError(f"PlannerConfig.temperature must be > 0, got {self.temperature!r}")
        if not self.init_std >= 0 or not self.std_decay > 0:
            raise ValueError(f"PlannerConfig needs init_std >= 0 and std_decay > 0, got {self.init_std}, {self.std_decay}")
        if not 0 < self.sample_decay <= 1:
            raise ValueError(f"PlannerConfig.sample_decay must be in (0, 1], got {self.sample_decay!r}")
        if self.sampling not in ("gaussian", "uniform"):
            raise ValueError(f"PlannerConfig.sampling must be 'gaussian' or 'uniform', got {self.sampling!r}")

    @property
    def samples_per_iteration(self) -> tuple[int, ...]:
        """:return: ``K_m`` of every iteration (never below 2 nor above ``n_samples``)."""
        return tuple(
            min(self.n_samples, max(2, round(self.n_samples * self.sample_decay**m))) for m in range(self.n_iterations)
        )


class PlanResult(NamedTuple):
    """What the planner returns for a batch of envs."""

    action: th.Tensor  # expert action a*, normalised: (batch, act_dim)
    score: th.Tensor  # score of a* (greedy) or the weighted score of the last iteration: (batch,)
    greedy_switched: th.Tensor  # 1 where the kept best was not the mean of its iteration: (batch,)


def pi2_weights(costs: th.Tensor, temperature: float) -> th.Tensor:
    """
    Path-integral probabilities of candidates from their costs (eqs. 6-9).

    ``S = (C - min C) / (max C - min C)``, ``w = softmax(-S / lambda)`` over the last dimension.
    When all costs are equal, ``S = 0`` and the weights are uniform (no division by zero).

    :param costs: ``C = -R``, shape (..., K)
    :param temperature: lambda
    :return: weights summing to one over K, shape (..., K)
    """
    c_min, c_max = th.aminmax(costs, dim=-1, keepdim=True)  # (..., 1) each
    # A range of zero (all costs equal) becomes the smallest normal float: S = 0, uniform weights.
    c_range = (c_max - c_min).clamp_min_(th.finfo(costs.dtype).tiny)
    return th.softmax((costs - c_min).div_(c_range).mul_(-1.0 / temperature), dim=-1)


@functools.lru_cache(maxsize=64)
def _discounts(gamma: float, horizon: int, dtype: th.dtype, device: th.device) -> th.Tensor:
    """:return: ``(1, gamma, ..., gamma^(H-1))``, (H,), made once per setting."""
    return th.tensor([gamma**j for j in range(horizon)], dtype=dtype, device=device)


@functools.lru_cache(maxsize=64)
def _mean_columns(samples_per_iteration: tuple[int, ...], dtype: th.dtype, device: th.device) -> th.Tensor:
    """:return: 1 at the columns of the concatenated candidates that hold an iteration's mean, (sum_m K_m,)."""
    flags = th.zeros(sum(samples_per_iteration), dtype=dtype, device=device)
    starts = [sum(samples_per_iteration[:m]) for m in range(len(samples_per_iteration))]
    flags[starts] = 1.0
    return flags


def reads_scores_on_host(device: th.device) -> bool:
    """
    :param device: where the planner runs
    :return: whether the planner reads a sum of the scores to skip the non-finite-score guard (a CPU);
        elsewhere the guard always runs, since the read would wait for the device
    """
    return device.type == "cpu"


def _uncached(function: Callable) -> Callable:
    """:return: an ``lru_cache``-wrapped function, or the function itself while ``torch.compile`` traces (a graph constant)."""
    return function.__wrapped__ if th.compiler.is_compiling() else function  # type: ignore[attr-defined]


def imagine_returns(
    obs: th.Tensor,
    candidates: th.Tensor,
    actor: StateFn,
    dynamics: TransitionFn,
    outcome_fn: OutcomeFn,
    value_fn: StateFn | None,
    horizon: int,
    gamma: float,
    first_step: tuple[th.Tensor, th.Tensor, th.Tensor] | None = None,
) -> th.Tensor:
    """
    Score candidate action sequences by imagined trajectories through the model (eqs. 13, 14).

    ``R = sum_{j<H} gamma^j r_j + gamma^H V(s_H)``; after a predicted termination later rewards and
    the bootstrap are masked to zero. Steps past the candidates' length take the actor's action.
    The model is rolled out first; rewards and terminations of all ``H`` steps are then one call of
    ``outcome_fn`` on the stacked transitions (the per-call overhead dominates on a CPU).

    :param obs: (B, obs_dim)
    :param candidates: (B, K, P, act_dim) with P <= horizon
    :param actor: normalised observation batch -> action mean
    :param dynamics: (s, a) -> s'
    :param outcome_fn: (s, a, s') -> (reward, terminated), shapes (N,) and (N,) bool
    :param value_fn: s -> V(s), shape (N,); None for Monte Carlo scoring
    :param horizon: number of imagined steps H
    :param gamma: discount
    :param first_step: the first step's next state, reward and termination, (N, obs), (N,), (N,), where
        the caller has them already for the first planned action (the training update's value gradient
        computes them): the model and ``outcome_fn`` then run from the second step on. Needs P >= 1
    :return: returns R, shape (B, K)
    """
    batch, n_samples, n_planned, act_dim = candidates.shape
    if first_step is not None and n_planned == 0:
        raise ValueError("imagine_returns: first_step needs the first action among the candidates (P >= 1)")
    n = batch * n_samples
    state = obs.unsqueeze(1).expand(batch, n_samples, obs.shape[-1]).reshape(n, -1)  # (N, obs), N = B*K
    flat = candidates.reshape(n, n_planned, act_dim)  # (N, P, A)
    states, actions = [state], []
    for j in range(horizon):
        action = flat[:, j] if j < n_planned else actor(state)  # (N, A)
        state = first_step[0] if j == 0 and first_step is not None else dynamics(state, action)  # (N, obs)
        states.append(state)
        actions.append(action)
    trajectory = th.stack(states)  # (H+1, N, obs)
    obs_dim = trajectory.shape[-1]
    start = 0 if first_step is None else 1  # steps whose outcome is given: none, or the first
    rows = (horizon - start) * n
    reward, terminated = outcome_fn(
        trajectory[start:-1].reshape(rows, obs_dim),
        th.cat(actions)[start * n :],  # ((H - start)*N, A)
        trajectory[start + 1 :].reshape(rows, obs_dim),
    )  # ((H - start)*N,), ((H - start)*N,)
    if first_step is not None:
        reward = th.cat([first_step[1], reward])  # (H*N,): the first step's reward, (N,), given
        terminated = th.cat([first_step[2], terminated])  # (H*N,)
    # alive[j] = no termination before step j: rewards up to and including the terminating step count.
    survives = (~terminated).to(obs.dtype).view(horizon, n)  # (H, N)
    alive = th.cat([survives.new_ones(1, n), survives]).cumprod_(dim=0)  # (H+1, N)
    discounts = _uncached(_discounts)(gamma, horizon, obs.dtype, obs.device)  # (H,)
    returns = discounts @ (alive[:horizon] * reward.view(horizon, n))  # (N,)
    if value_fn is not None:
        returns.addcmul_(alive[horizon], value_fn(state), value=gamma**horizon)
    return returns.view(batch, n_samples)


def draw_noise(
    config: PlannerConfig, batch: int, act_dim: int, generator: th.Generator | None, dtype: th.dtype, device: th.device
) -> th.Tensor:
    """
    The sampling noise of one plan, as :func:`plan` draws it when given none.

    :param config: planner settings
    :param batch: envs B
    :param act_dim: action size A
    :param generator: the planner's generator
    :param dtype: dtype of the observations
    :param device: device of the observations
    :return: standard normal (uniform on [0, 1) for uniform sampling) noise, (M, B, K, P, A)
    """
    n_planned = config.horizon if config.open_loop else 1
    shape = (config.n_iterations, batch, config.n_samples, n_planned, act_dim)
    draw = th.rand if config.sampling == "uniform" else th.randn
    return draw(shape, generator=generator, dtype=dtype, device=device)


def plan(
    obs: th.Tensor,
    actor: StateFn,
    dynamics: TransitionFn,
    outcome_fn: OutcomeFn,
    value_fn: StateFn | None,
    config: PlannerConfig,
    gamma: float,
    generator: th.Generator | None,
    init_mean: th.Tensor | None = None,
    noise: th.Tensor | None = None,
    read_scores: bool | None = None,
) -> PlanResult:
    """
    Plan the expert action for a batch of observations (Algorithm 1, inner loop).

    All ``B x K`` imagined trajectories of an iteration are one batched computation.

    :param obs: (B, obs_dim)
    :param actor: s -> action mean in [-1, 1]
    :param dynamics: (s, a) -> s'
    :param outcome_fn: (s, a, s') -> (reward, terminated)
    :param value_fn: s -> V(s) (used only when ``config.use_critic``)
    :param config: planner settings
    :param gamma: discount
    :param generator: the planner's own random generator (unused when ``noise`` is given)
    :param init_mean: starting mean of the sequence, (B, P, act_dim); default: the actor's action
        for the first step (and zeros for the rest of an open-loop sequence)
    :param noise: pre-drawn standard sampling noise, (M, B, K, P, act_dim) (standard normal, or uniform
        on [0, 1) for uniform sampling); iteration ``m`` uses its first ``K_m`` candidates (see
        ``sample_decay``); default: drawn from ``generator``
    :param read_scores: read a sum of each iteration's scores on the host to skip the non-finite
        guard when all are finite (the same plans either way); default: on a CPU
        (:func:`reads_scores_on_host`). A compiled planner runs the guard always
    :return: expert actions and statistics
    """
    batch = obs.shape[0]
    n_planned = config.horizon if config.open_loop else 1
    n_samples = config.n_samples
    samples_per_iteration = config.samples_per_iteration  # K_m
    if init_mean is None:
        first = actor(obs)  # (B, A)
        mean = first.new_zeros(batch, n_planned, first.shape[-1])  # (B, P, A)
        mean[:, 0] = first
    else:
        mean = init_mean.clone()
    act_dim = mean.shape[-1]
    value = value_fn if config.use_critic else None
    on_host = reads_scores_on_host(obs.device) if read_scores is None else read_scores

    scores_seen, actions_seen = [], []  # per iteration: (B, K_m) scores and (B, K_m, A) first actions
    std = config.init_std
    shape = (config.n_iterations, batch, n_samples, n_planned, act_dim)
    if noise is None:
        noise = draw_noise(config, batch, act_dim, generator, obs.dtype, obs.device)  # (M, B, K, P, A)
    elif noise.shape != shape:
        raise ValueError(f"noise must have shape {shape} (M, B, K, P, A), got {tuple(noise.shape)}")
    else:
        noise = noise.clone()  # the caller's tensor stays as it was
    if config.sampling != "uniform":
        noise[:, :, 0] = 0.0  # eq. 5: the current mean is always a candidate (it lies in the box)
    for m, k_m in enumerate(samples_per_iteration):
        noise_m = noise[m, :, :k_m]  # (B, K_m, P, A), a view
        if config.sampling == "uniform":
            candidates = noise_m * 2.0 - 1.0  # (B, K_m, P, A)
        else:
            candidates = th.add(mean.unsqueeze(1), noise_m, alpha=std).clamp_(-1.0, 1.0)  # (B, K_m, P, A)
        returns = imagine_returns(obs, candidates, actor, dynamics, outcome_fn, value, config.horizon, gamma)  # (B, K_m)
        keep = None
        # One reduction decides (a NaN or inf anywhere makes the sum non-finite; a finite sum that
        # overflows only sends finite scores down the careful path): ~15 us less than isfinite().all().
        # Off the CPU the careful path always runs: reading the sum would wait for the device.
        if not on_host or not math.isfinite(returns.sum().item()):
            # A model that diverged must not poison the update: non-finite scores get the lowest finite
            # score for the weighting and zero weight afterwards (all non-finite: uniform weights).
            finite = th.isfinite(returns)  # (B, K_m)
            floor = th.where(finite, returns, th.full_like(returns, th.inf)).min(dim=1, keepdim=True).values
            floor = th.where(th.isfinite(floor), floor, th.zeros_like(floor))
            returns = th.where(finite, returns, floor.expand_as(returns))
            keep = finite | ~finite.any(dim=1, keepdim=True)  # (B, K_m)
        rank_score = returns if keep is None else th.where(keep, returns, th.full_like(returns, -th.inf))

        if config.greedy:
            scores_seen.append(rank_score)
            actions_seen.append(candidates[:, :, 0])
            if m == config.n_iterations - 1:
                break  # the last mean would only feed another iteration: greedy returns the best seen

        # Path-integral update of the mean (eqs. 6-9), cost C = -R.
        weights = pi2_weights(-returns, config.temperature)  # (B, K_m)
        if keep is not None:
            weights = weights * keep
            weights = weights / weights.sum(dim=1, keepdim=True)
        mean = (weights.view(batch, k_m, 1, 1) * candidates).sum(dim=1)  # (B, P, A)
        std *= config.std_decay

    if config.greedy:
        # Greedy keep-best: the best candidate over all iterations (the earliest one on ties).
        best_score, best = th.cat(scores_seen, dim=1).max(dim=1)  # (B,), (B,) index into sum_m K_m
        best_action = th.cat(actions_seen, dim=1)[th.arange(batch, device=obs.device), best]  # (B, A)
        if config.sampling == "uniform":  # no mean candidate: every pick counts as a switch
            switched = th.ones_like(best_score)
        else:
            switched = 1.0 - _uncached(_mean_columns)(samples_per_iteration, obs.dtype, obs.device)[best]
        return PlanResult(best_action, best_score, switched)
    weighted_score = (weights * returns).sum(dim=1)  # (B,) the last iteration's
    return PlanResult(mean[:, 0], weighted_score, th.zeros(batch, dtype=obs.dtype, device=obs.device))
