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


@dataclass(frozen=True)
class KnownTask:
    """
    Reward and termination of one environment, with the observation size they expect.

    :param reward_fn: ``r(s, a, s')`` on batches
    :param termination_fn: ``done(s')`` on batches
    :param obs_dim: size of the flat observation the functions index into
    """

    reward_fn: RewardFn
    termination_fn: TerminationFn
    obs_dim: int


def inverted_pendulum_termination(next_obs: th.Tensor) -> th.Tensor:
    """InvertedPendulum: the pole leaves ``|theta| <= 0.2`` or the state is not finite."""
    return (next_obs[:, 1].abs() > 0.2) | ~th.isfinite(next_obs).all(dim=1)


def inverted_pendulum_v5_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedPendulum-v5: 1 for every step that does not terminate, 0 for the terminating one."""
    return (~inverted_pendulum_termination(next_obs)).to(next_obs.dtype)


def inverted_pendulum_v4_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedPendulum-v4: 1 for every step, the terminating one included."""
    return th.ones_like(next_obs[:, 0])


def _double_pendulum_tip(next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    # obs: [x, sin t1, sin t2, cos t1, cos t2, ...]; sin/cos(t1 + t2) by the addition theorems.
    x, s1, s2, c1, c2 = (next_obs[:, i] for i in range(5))
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    x_tip = x + 0.6 * s1 + 0.6 * s12
    y_tip = 0.6 * c1 + 0.6 * c12
    return x_tip, y_tip


def inverted_double_pendulum_termination(next_obs: th.Tensor) -> th.Tensor:
    """InvertedDoublePendulum: the tip falls to ``y <= 1``."""
    _, y_tip = _double_pendulum_tip(next_obs)
    return ~(y_tip > 1.0)


def _double_pendulum_penalties(next_obs: th.Tensor) -> th.Tensor:
    x_tip, y_tip = _double_pendulum_tip(next_obs)
    dist_penalty = 0.01 * x_tip**2 + (y_tip - 2.0) ** 2
    # Angular velocities (qvel[1:3]), clipped to +-10 in the observation.
    vel_penalty = 1e-3 * next_obs[:, 6] ** 2 + 5e-3 * next_obs[:, 7] ** 2
    return dist_penalty + vel_penalty


def inverted_double_pendulum_v5_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedDoublePendulum-v5: ``10 alive - 0.01 x_tip^2 - (y_tip - 2)^2 - 1e-3 w1^2 - 5e-3 w2^2``."""
    alive = (~inverted_double_pendulum_termination(next_obs)).to(next_obs.dtype)
    return 10.0 * alive - _double_pendulum_penalties(next_obs)


def inverted_double_pendulum_v4_reward(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    """InvertedDoublePendulum-v4: as v5, but the alive bonus of 10 is paid on the terminating step too."""
    return 10.0 - _double_pendulum_penalties(next_obs)


KNOWN_TASKS: dict[str, KnownTask] = {
    "InvertedPendulum-v4": KnownTask(inverted_pendulum_v4_reward, inverted_pendulum_termination, 4),
    "InvertedPendulum-v5": KnownTask(inverted_pendulum_v5_reward, inverted_pendulum_termination, 4),
    "InvertedDoublePendulum-v4": KnownTask(inverted_double_pendulum_v4_reward, inverted_double_pendulum_termination, 11),
    "InvertedDoublePendulum-v5": KnownTask(inverted_double_pendulum_v5_reward, inverted_double_pendulum_termination, 9),
}


def register_task(env_id: str, reward_fn: RewardFn, termination_fn: TerminationFn, obs_dim: int) -> None:
    """
    Register the reward and termination of another environment, so ``reward_model="auto"`` uses them.

    :param env_id: gymnasium id, e.g. ``"MyEnv-v0"``
    :param reward_fn: ``r(s, a, s')`` on batched tensors, returning shape (batch,)
    :param termination_fn: ``done(s')`` on batched tensors, returning a bool tensor of shape (batch,)
    :param obs_dim: flat observation size the functions expect
    """
    KNOWN_TASKS[env_id] = KnownTask(reward_fn, termination_fn, obs_dim)
