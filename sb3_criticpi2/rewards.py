"""
Known reward and termination functions (paper Table 2), registered by gymnasium env id.

Every function works on batched torch tensors in the environment's own units:
``reward_fn(obs, action, next_obs) -> (batch,)`` and ``termination_fn(next_obs) -> (batch,) bool``.
Envs without an entry get learned reward and termination heads instead.
"""

from collections.abc import Callable
from dataclasses import dataclass

import torch as th

RewardFn = Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]
TerminationFn = Callable[[th.Tensor], th.Tensor]
OutcomeFn = Callable[[th.Tensor, th.Tensor, th.Tensor], tuple[th.Tensor, th.Tensor]]


@dataclass(frozen=True)
class KnownTask:
    """
    Reward and termination of one environment, with the observation size they expect.

    :param reward_fn: ``r(s, a, s')`` on batches
    :param termination_fn: ``done(s')`` on batches
    :param obs_dim: size of the flat observation the functions index into
    :param outcome_fn: both at once, ``(s, a, s') -> (r, done)``, sharing their work (the planner's
        hot path); None combines the two functions
    """

    reward_fn: RewardFn
    termination_fn: TerminationFn
    obs_dim: int
    outcome_fn: OutcomeFn | None = None

    def outcome(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """:return: rewards (N,) and terminations (N,) bool."""
        if self.outcome_fn is not None:
            return self.outcome_fn(obs, action, next_obs)
        return self.reward_fn(obs, action, next_obs), self.termination_fn(next_obs)


def inverted_pendulum_termination(next_obs: th.Tensor) -> th.Tensor:
    """InvertedPendulum: the pole leaves ``|theta| <= 0.2`` or the state is not finite."""
    return (next_obs[:, 1].abs() > 0.2) | ~th.isfinite(next_obs).all(dim=1)


def inverted_pendulum_v5_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedPendulum-v5: 1 for every step that does not terminate, 0 for the terminating one."""
    return (~inverted_pendulum_termination(next_obs)).to(next_obs.dtype)


def inverted_pendulum_v5_outcome(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """InvertedPendulum-v5 reward and termination, sharing the termination test."""
    terminated = inverted_pendulum_termination(next_obs)
    return (~terminated).to(next_obs.dtype), terminated


def inverted_pendulum_v4_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedPendulum-v4: 1 for every step, the terminating one included."""
    return th.ones_like(next_obs[:, 0])


# The tip as an affine map of observation features (sin/cos of t1 + t2 by the addition theorems):
# (x, s1, s2, c1, c2, w0, w1, w2) and (s1 c2, c1 s2, c1 c2, s1 s2) -> (x_tip, y_tip - 2, w1, w2).
_PRODUCT_LEFT = th.tensor([1, 3, 3, 1])  # s1, c1, c1, s1
_PRODUCT_RIGHT = th.tensor([4, 2, 4, 2])  # c2, s2, c2, s2
_TIP_FROM_OBS = th.tensor(
    [
        # x_tip y-2  w1   w2
        [1.0, 0.0, 0.0, 0.0],  # x
        [0.6, 0.0, 0.0, 0.0],  # s1
        [0.0, 0.0, 0.0, 0.0],  # s2
        [0.0, 0.6, 0.0, 0.0],  # c1
        [0.0, 0.0, 0.0, 0.0],  # c2
        [0.0, 0.0, 0.0, 0.0],  # w0 (cart velocity)
        [0.0, 0.0, 1.0, 0.0],  # w1 (qvel[1], clipped to +-10)
        [0.0, 0.0, 0.0, 1.0],  # w2 (qvel[2])
    ]
)
_TIP_FROM_PRODUCTS = th.tensor(
    [
        [0.6, 0.0, 0.0, 0.0],  # s1 c2
        [0.6, 0.0, 0.0, 0.0],  # c1 s2
        [0.0, 0.6, 0.0, 0.0],  # c1 c2
        [0.0, -0.6, 0.0, 0.0],  # s1 s2
    ]
)
_TIP_OFFSET = th.tensor([0.0, -2.0, 0.0, 0.0])
# Penalty weights of x_tip^2, (y_tip - 2)^2, w1^2, w2^2.
_PENALTY_WEIGHTS = th.tensor([0.01, 1.0, 1e-3, 5e-3])
# One GEMM gives the affine part of the tip and the factors of the products: the columns of
# (x_tip, y-2, w1, w2 | s1, c1, c1, s1 | c2, s2, c2, s2), 8 x 12. Selecting by a one-hot GEMM
# is exact and cost 20 instead of 61 us for two index gathers on 1,536 rows (16 envs, one core).
_SELECT = th.eye(8)
_TIP_AND_FACTORS = th.cat([_TIP_FROM_OBS, _SELECT[:, _PRODUCT_LEFT], _SELECT[:, _PRODUCT_RIGHT]], dim=1)
_TIP_AND_FACTORS_OFFSET = th.cat([_TIP_OFFSET, th.zeros(8)])
# Copies per (dtype, device), made at the first call there.
_CONSTANTS: dict[tuple[th.dtype, th.device], tuple[th.Tensor, ...]] = {
    (th.float32, th.device("cpu")): (_TIP_AND_FACTORS_OFFSET, _TIP_AND_FACTORS, _TIP_FROM_PRODUCTS, _PENALTY_WEIGHTS)
}


def inverted_double_pendulum_v5_outcome(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """InvertedDoublePendulum-v5 reward and termination from one batched tip computation."""
    penalty, alive = _double_pendulum_penalty(next_obs)
    return alive * 10.0 - penalty, ~alive


def _double_pendulum_penalty(next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """
    :return: ``0.01 x_tip^2 + (y_tip - 2)^2 + 1e-3 w1^2 + 5e-3 w2^2``, (N,), and whether the tip is
        above ``y = 1`` (False for a non-finite state), (N,) bool
    """
    key = (next_obs.dtype, next_obs.device)
    if key not in _CONSTANTS:
        _CONSTANTS[key] = tuple(c.to(device=key[1], dtype=key[0]) for c in _CONSTANTS[th.float32, th.device("cpu")])
    offset, tip_and_factors, from_products, weights = _CONSTANTS[key]
    parts = th.addmm(offset, next_obs[:, :8], tip_and_factors)  # (N, 12): affine tip part, left, right factors
    products = parts[:, 4:8] * parts[:, 8:]  # (N, 4): s1 c2, c1 s2, c1 c2, s1 s2
    terms = th.addmm(parts[:, :4], products, from_products)  # (N, 4)
    return terms.square() @ weights, terms[:, 1] > -1.0


def inverted_double_pendulum_termination(next_obs: th.Tensor) -> th.Tensor:
    """InvertedDoublePendulum: the tip falls to ``y <= 1``."""
    return ~_double_pendulum_penalty(next_obs)[1]


def inverted_double_pendulum_v4_outcome(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """InvertedDoublePendulum-v4 reward and termination, sharing the tip computation."""
    penalty, alive = _double_pendulum_penalty(next_obs)
    return 10.0 - penalty, ~alive


def inverted_double_pendulum_v5_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedDoublePendulum-v5: ``10 alive - 0.01 x_tip^2 - (y_tip - 2)^2 - 1e-3 w1^2 - 5e-3 w2^2``."""
    return inverted_double_pendulum_v5_outcome(obs, action, next_obs)[0]


def inverted_double_pendulum_v4_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedDoublePendulum-v4: as v5, but the alive bonus of 10 is paid on the terminating step too."""
    return inverted_double_pendulum_v4_outcome(obs, action, next_obs)[0]


KNOWN_TASKS: dict[str, KnownTask] = {
    "InvertedPendulum-v4": KnownTask(inverted_pendulum_v4_reward, inverted_pendulum_termination, 4),
    "InvertedPendulum-v5": KnownTask(
        inverted_pendulum_v5_reward, inverted_pendulum_termination, 4, inverted_pendulum_v5_outcome
    ),
    "InvertedDoublePendulum-v4": KnownTask(
        inverted_double_pendulum_v4_reward, inverted_double_pendulum_termination, 11, inverted_double_pendulum_v4_outcome
    ),
    "InvertedDoublePendulum-v5": KnownTask(
        inverted_double_pendulum_v5_reward, inverted_double_pendulum_termination, 9, inverted_double_pendulum_v5_outcome
    ),
}


def register_task(
    env_id: str, reward_fn: RewardFn, termination_fn: TerminationFn, obs_dim: int, outcome_fn: OutcomeFn | None = None
) -> None:
    """
    Register the reward and termination of another environment, so ``reward_model="auto"`` uses them.

    :param env_id: gymnasium id, e.g. ``"MyEnv-v0"``
    :param reward_fn: ``r(s, a, s')`` on batched tensors, returning shape (batch,)
    :param termination_fn: ``done(s')`` on batched tensors, returning a bool tensor of shape (batch,)
    :param obs_dim: flat observation size the functions expect
    :param outcome_fn: optional fused ``(s, a, s') -> (r, done)`` for speed
    """
    KNOWN_TASKS[env_id] = KnownTask(reward_fn, termination_fn, obs_dim, outcome_fn)
