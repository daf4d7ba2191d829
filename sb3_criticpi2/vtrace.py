"""V-trace value targets (paper eq. 15, in the form of Espeholt et al. 2018, IMPALA)."""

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
