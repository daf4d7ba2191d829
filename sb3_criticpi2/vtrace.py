"""V-trace value targets (paper eq. 15, in the form of Espeholt et al. 2018, IMPALA)."""

from collections.abc import Callable

import torch as th


def vtrace_targets(
    values: th.Tensor,
    next_values: th.Tensor,
    rewards: th.Tensor,
    terminations: th.Tensor,
    log_rhos: th.Tensor,
    mask: th.Tensor,
    gamma: float,
    rho_bar: float = 1.0,
    c_bar: float = 1.0,
) -> th.Tensor:
    """
    V-trace target ``v_s`` for the first state of each sequence ``x_s ... x_{s+n}``::

        v_s = V(x_s) + sum_{t=s}^{s+n-1} gamma^(t-s) (prod_{i=s}^{t-1} c_i) delta_t
        delta_t = rho_t (r_t + gamma (1 - done_t) V(x_{t+1}) - V(x_t))
        rho_t = min(rho_bar, pi(a_t|x_t) / mu(a_t|x_t)),  c_i = min(c_bar, pi(a_i|x_i) / mu(a_i|x_i))

    ``next_values`` holds ``V`` of each transition's own next observation, so a time-limit
    truncation bootstraps from the terminal observation while a termination (``done_t = 1``)
    does not bootstrap. Steps whose ``mask`` is 0 (after the sequence ended or past the
    replay buffer's write position) contribute nothing. A pure function: no gradient flows.

    :param values: ``V(x_t)``, shape (batch, n)
    :param next_values: ``V(x_{t+1})`` of each transition, shape (batch, n)
    :param rewards: ``r_t``, shape (batch, n)
    :param terminations: 1 where ``x_{t+1}`` is terminal (not a truncation), shape (batch, n)
    :param log_rhos: ``log pi(a_t|x_t) - log mu(a_t|x_t)``, shape (batch, n)
    :param mask: 1 for steps that belong to the sequence, shape (batch, n); the first step must be 1
    :param gamma: discount factor
    :param rho_bar: truncation level of the importance weights in ``delta_t`` (``float("inf")``: none)
    :param c_bar: truncation level of the trace coefficients ``c_i`` (``float("inf")``: none)
    :return: the targets ``v_s``, shape (batch,)
    """
    with th.no_grad():
        valid = mask > 0
        # Steps outside the sequence get ratio 1 and no contribution (avoids inf * 0 with unbounded bars).
        ratios = th.where(valid, th.exp(log_rhos), th.ones_like(log_rhos))
        rhos = th.clamp(ratios, max=rho_bar)  # (batch, n)
        cs = th.where(valid, th.clamp(ratios, max=c_bar), th.zeros_like(ratios))  # (batch, n)
        td = rewards + gamma * (1.0 - terminations) * next_values - values
        deltas = th.where(valid, rhos * td, th.zeros_like(td))  # (batch, n)
        n = values.shape[1]
        discounts = gamma ** th.arange(n, dtype=values.dtype, device=values.device)  # (n,)
        # prod_{i=s}^{t-1} c_i: an exclusive cumulative product, 1 for t = s.
        ones = th.ones_like(cs[:, :1])
        trace = th.cumprod(th.cat([ones, cs[:, :-1]], dim=1), dim=1)  # (batch, n)
        return values[:, 0] + (discounts * trace * deltas).sum(dim=1)


def _last_steps(mask: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """:return: row indices and the index of each sequence's last step (``mask`` is a prefix of ones), (batch,) each."""
    return th.arange(mask.shape[0], device=mask.device), mask.sum(dim=1).long() - 1


def sequence_values(
    value_fn: Callable[[th.Tensor], th.Tensor], observations: th.Tensor, next_observations: th.Tensor, mask: th.Tensor
) -> tuple[th.Tensor, th.Tensor]:
    """
    ``V(x_t)`` and ``V(x_{t+1})`` of replay sequences in one call on ``n + 1`` states per sequence.

    Inside a sequence the next observation of step ``t`` is the observation of step ``t + 1``;
    only the last step of each sequence (``mask`` 1, then 0 or the end) needs its own next
    observation: the terminal observation of a truncation, or the newest stored transition. Steps
    after the last carry the value 0 (V-trace masks them). This evaluates ``n + 1`` instead of
    ``2 n`` states per sequence.

    :param value_fn: states ``(N, obs_dim)`` -> values ``(N,)``
    :param observations: ``x_t``, shape (batch, n, obs_dim)
    :param next_observations: each transition's next observation, shape (batch, n, obs_dim)
    :param mask: 1 for steps of the sequence, a prefix of ones per row, shape (batch, n)
    :return: values and next values, each (batch, n)
    """
    batch, n, obs_dim = observations.shape
    rows, last = _last_steps(mask)  # (batch,) each
    states = th.cat([observations.reshape(batch * n, obs_dim), next_observations[rows, last]])  # (batch*(n+1), obs)
    out = value_fn(states)
    values = out[: batch * n].view(batch, n)  # (batch, n)
    next_values = th.cat([values[:, 1:], values.new_zeros(batch, 1)], dim=1)  # (batch, n) V(x_{t+1}) inside
    next_values[rows, last] = out[batch * n :]  # the last step's own next observation
    return values, next_values


def bootstrap_observations(next_observations: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """
    The next observation of each sequence's last step: the state an n-step return bootstraps from.

    :param next_observations: each transition's next observation, shape (batch, n, obs_dim)
    :param mask: 1 for steps of the sequence, a prefix of ones per row, shape (batch, n)
    :return: shape (batch, obs_dim)
    """
    rows, last = _last_steps(mask)  # (batch,) each
    return next_observations[rows, last]


def nstep_targets(
    bootstrap_values: th.Tensor, rewards: th.Tensor, terminations: th.Tensor, mask: th.Tensor, gamma: float
) -> th.Tensor:
    """
    V-trace targets (eq. 15) when every ratio ``rho_t``, ``c_i`` is 1, in closed form.

    With ``rho_t = c_i = 1`` the ``V(x_t)`` terms of consecutive ``delta_t`` cancel (inside a
    sequence the next observation of step ``t`` is the observation of step ``t + 1``), leaving the
    n-step return ``sum_{t<L} gamma^t r_t + gamma^L (1 - done_{L-1}) V(x_{s+L})`` over the ``L``
    steps of the sequence. So only the bootstrap state needs the critic: one state per sequence
    instead of ``n + 1``. This is V-trace with target policy = behaviour policy, or with
    ``rho_bar, c_bar >= 1`` and on-policy data; :func:`vtrace_targets` is the general form.

    :param bootstrap_values: ``V`` of each sequence's last next observation (see
        :func:`bootstrap_observations`), shape (batch,)
    :param rewards: ``r_t``, shape (batch, n)
    :param terminations: 1 where ``x_{t+1}`` is terminal (not a truncation), shape (batch, n)
    :param mask: 1 for steps that belong to the sequence, a prefix of ones per row, shape (batch, n)
    :param gamma: discount factor
    :return: the targets, shape (batch,)
    """
    with th.no_grad():
        n = rewards.shape[1]
        discounts = gamma ** th.arange(n + 1, dtype=rewards.dtype, device=rewards.device)  # (n+1,)
        rows, last = _last_steps(mask)  # (batch,) each; the sequence has L = last + 1 steps
        alive = 1.0 - terminations[rows, last]  # (batch,) no bootstrap after a termination
        return (mask * rewards) @ discounts[:n] + discounts[last + 1] * alive * bootstrap_values
