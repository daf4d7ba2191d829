import math

import numpy as np
import pytest
import torch as th

from sb3_criticpi2.vtrace import vtrace_targets


def reference_vtrace(values, next_values, rewards, terms, log_rhos, mask, gamma, rho_bar, c_bar):
    """Plain loops, written from the equations (IMPALA form of paper eq. 15)."""
    batch, n = values.shape
    out = np.zeros(batch)
    for b in range(batch):
        v = values[b, 0]
        for t in range(n):
            if mask[b, t] == 0:
                break
            c_prod = 1.0
            for i in range(t):
                c_prod *= min(c_bar, math.exp(log_rhos[b, i]))
            rho = min(rho_bar, math.exp(log_rhos[b, t]))
            delta = rho * (rewards[b, t] + gamma * (1.0 - terms[b, t]) * next_values[b, t] - values[b, t])
            v += gamma**t * c_prod * delta
        out[b] = v
    return out


def random_case(rng, batch=64, n=5):
    values = rng.normal(size=(batch, n))
    next_values = rng.normal(size=(batch, n))
    rewards = rng.normal(size=(batch, n))
    terms = (rng.random((batch, n)) < 0.15).astype(float)
    log_rhos = rng.normal(scale=0.7, size=(batch, n))
    # Mask: the sequence runs until a random end (termination or truncation, kept in) or the data's end.
    ends = rng.integers(0, n, size=batch)
    mask = (np.arange(n)[None] <= ends[:, None]).astype(float)
    return values, next_values, rewards, terms, log_rhos, mask


def as_t(*arrays):
    return [th.as_tensor(a, dtype=th.float64) for a in arrays]


@pytest.mark.parametrize("rho_bar,c_bar", [(1.0, 1.0), (2.0, 0.5), (math.inf, math.inf), (0.7, math.inf)])
def test_matches_loop_reference(rho_bar, c_bar):
    rng = np.random.default_rng(0)
    case = random_case(rng)
    expected = reference_vtrace(*case, gamma=0.97, rho_bar=rho_bar, c_bar=c_bar)
    got = vtrace_targets(*as_t(*case), gamma=0.97, rho_bar=rho_bar, c_bar=c_bar)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-10, atol=1e-10)


def n_step_return(rewards, next_values, terms, mask, gamma):
    """sum_t gamma^t r_t + gamma^(T) (1 - done) V(x'_T) at the last step T in the sequence."""
    batch, n = rewards.shape
    out = np.zeros(batch)
    for b in range(batch):
        ret, last = 0.0, 0
        for t in range(n):
            if mask[b, t] == 0:
                break
            ret += gamma**t * rewards[b, t]
            last = t
        ret += gamma ** (last + 1) * (1.0 - terms[b, last]) * next_values[b, last]
        out[b] = ret
    return out


@pytest.mark.parametrize("bars", [(math.inf, math.inf), (1.0, 1.0)])
def test_unit_ratios_give_n_step_return(bars):
    # Ratios of exactly 1 (on-policy) and consistent values (V(x_{t+1}) is the next step's V(x_t)):
    # V-trace must reduce to the n-step return, with no bootstrap after a termination and a
    # bootstrap from the terminal observation at a truncation.
    rng = np.random.default_rng(1)
    values, next_values, rewards, terms, _, mask = random_case(rng)
    # Terminations only at the end of a sequence (a truncation elsewhere: end without termination).
    ends = mask.sum(axis=1).astype(int) - 1
    terms = np.zeros_like(terms)
    is_term = rng.random(len(ends)) < 0.5
    terms[np.arange(len(ends)), ends] = is_term
    values[:, 1:] = next_values[:, :-1]
    log_rhos = np.zeros_like(values)
    expected = n_step_return(rewards, next_values, terms, mask, 0.99)
    got = vtrace_targets(
        *as_t(values, next_values, rewards, terms, log_rhos, mask), gamma=0.99, rho_bar=bars[0], c_bar=bars[1]
    )
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-10, atol=1e-10)


def test_termination_inside_sequence_stops_bootstrap():
    values = th.tensor([[1.0, 2.0, 3.0]], dtype=th.float64)
    next_values = th.tensor([[2.0, 50.0, 4.0]], dtype=th.float64)
    rewards = th.tensor([[1.0, 1.0, 1.0]], dtype=th.float64)
    terms = th.tensor([[0.0, 1.0, 0.0]], dtype=th.float64)
    mask = th.tensor([[1.0, 1.0, 0.0]], dtype=th.float64)
    got = vtrace_targets(values, next_values, rewards, terms, th.zeros_like(values), mask, gamma=0.5)
    # r0 + g r1, and nothing after the terminating step.
    assert got.item() == pytest.approx(1.0 + 0.5 * 1.0)


def test_zero_ratios_keep_the_value():
    rng = np.random.default_rng(2)
    values, next_values, rewards, terms, _, mask = random_case(rng)
    log_rhos = np.full_like(values, -50.0)
    got = vtrace_targets(*as_t(values, next_values, rewards, terms, log_rhos, mask), gamma=0.99)
    np.testing.assert_allclose(got.numpy(), values[:, 0], atol=1e-12)


def replay_sequences(buffer_size: int, steps: int, n_envs: int, rewards: bool = False):
    """Sequences from a buffer with terminations, truncations, wraparound; observation = (time, env)."""
    from gymnasium import spaces

    from sb3_criticpi2.buffers import CriticPI2ReplayBuffer

    obs_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    buf = CriticPI2ReplayBuffer(buffer_size * n_envs, obs_space, spaces.Box(-1, 1, (1,)), device="cpu", n_envs=n_envs)
    ends = {7: "done", 15: "timeout", 16: "done", 40: "timeout", 41: "timeout", 77: "done", 100: "timeout"}
    ends.update({110: "done", 121: "done"})
    for t in range(steps):
        obs = np.array([[t, e] for e in range(n_envs)], dtype=np.float32)
        end = [ends.get(t + 3 * e) for e in range(n_envs)]
        # Inside an episode the next observation is the next stored one; at an end it is the terminal one.
        next_obs = np.array([[1000 + t if end[e] else t + 1, e] for e in range(n_envs)], dtype=np.float32)
        infos = [{"TimeLimit.truncated": end[e] == "timeout"} for e in range(n_envs)]
        buf.set_pending(np.zeros((n_envs, 1)), np.zeros(n_envs))
        reward = np.cos(obs[:, 0] + 0.5 * obs[:, 1]) if rewards else np.zeros(n_envs)
        buf.add(obs, next_obs, np.zeros((n_envs, 1)), reward, np.array([e is not None for e in end]), infos)
    np.random.seed(0)
    return buf.sample_sequences(1000, 5)


@pytest.mark.parametrize("buffer_size,steps,n_envs", [(200, 120, 1), (40, 130, 2)])
def test_sequence_values_equal_values_of_each_state(buffer_size, steps, n_envs):
    """One call on n + 1 states per sequence gives V(x_t) and V(x_{t+1}) of every step in the sequence."""
    from sb3_criticpi2.vtrace import sequence_values

    seq = replay_sequences(buffer_size, steps, n_envs)
    weights = th.tensor([0.3, -1.7])

    def value_fn(x):
        return th.sin(x @ weights)

    values, next_values = sequence_values(value_fn, seq.observations, seq.next_observations, seq.mask)
    inside = seq.mask.bool()
    assert inside[:, 0].all() and (~inside).any() and inside.all(dim=1).any()
    th.testing.assert_close(values[inside], value_fn(seq.observations[inside]))
    th.testing.assert_close(next_values[inside], value_fn(seq.next_observations[inside]))


@pytest.mark.parametrize("buffer_size,steps,n_envs", [(200, 120, 1), (40, 130, 2)])
@pytest.mark.parametrize("bars", [(1.0, 1.0), (float("inf"), float("inf"))])
def test_nstep_targets_equal_vtrace_with_unit_ratios(buffer_size, steps, n_envs, bars):
    """The closed form (one bootstrap state per sequence) equals eq. 15 with all ratios 1 on replay sequences."""
    from sb3_criticpi2.vtrace import bootstrap_observations, nstep_targets, sequence_values

    seq = replay_sequences(buffer_size, steps, n_envs, rewards=True)
    assert seq.terminations.any() and (seq.rewards != 0).any()

    def value_fn(x):
        return 3.0 + th.sin(x @ th.tensor([0.3, -1.7]))

    values, next_values = sequence_values(value_fn, seq.observations, seq.next_observations, seq.mask)
    expected = vtrace_targets(values, next_values, seq.rewards, seq.terminations, th.zeros_like(values), seq.mask, 0.9, *bars)
    bootstrap = value_fn(bootstrap_observations(seq.next_observations, seq.mask))
    got = nstep_targets(bootstrap, seq.rewards, seq.terminations, seq.mask, 0.9)
    th.testing.assert_close(got, expected)
    # A termination cuts the bootstrap: those targets are the plain discounted reward sums.
    ended = seq.terminations[th.arange(len(got)), seq.mask.sum(dim=1).long() - 1].bool()
    assert ended.any() and (~ended).any()
    th.testing.assert_close(got[ended], (seq.mask * seq.rewards)[ended] @ 0.9 ** th.arange(5.0))
