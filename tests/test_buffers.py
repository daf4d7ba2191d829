import numpy as np
import pytest
from gymnasium import spaces

from sb3_criticpi2.buffers import CriticPI2ReplayBuffer

OBS = spaces.Box(-np.inf, np.inf, (2,), np.float32)
ACT = spaces.Box(-1, 1, (1,), np.float32)


def filled(buffer_size, n_envs, steps, dones=(), timeouts=()):
    """Step t of env e stores obs = [t, e]; dones/timeouts are (t, e) pairs."""
    buf = CriticPI2ReplayBuffer(buffer_size * n_envs, OBS, ACT, device="cpu", n_envs=n_envs)
    for t in range(steps):
        obs = np.array([[t, e] for e in range(n_envs)], dtype=np.float32)
        done = np.array([(t, e) in dones or (t, e) in timeouts for e in range(n_envs)])
        infos = [{"TimeLimit.truncated": (t, e) in timeouts} for e in range(n_envs)]
        buf.set_pending(np.full((n_envs, 1), 0.5), np.full(n_envs, -1.0))
        buf.add(obs, obs + 1, np.zeros((n_envs, 1)), np.full(n_envs, float(t)), done, infos)
    return buf


def sequences(buf, n=4, batch=2000):
    np.random.seed(0)
    s = buf.sample_sequences(batch, n)
    return s.observations.numpy(), s.mask.numpy(), s.terminations.numpy(), s


def test_sequences_stop_at_terminations_and_truncations():
    buf = filled(100, 1, 50, dones={(10, 0)}, timeouts={(20, 0)})
    obs, mask, terms, seq = sequences(buf)
    start = obs[:, 0, 0]
    for b in range(len(start)):
        t0 = int(start[b])
        valid = mask[b].astype(bool)
        steps = obs[b, valid, 0]
        assert (steps == t0 + np.arange(valid.sum())).all(), "steps inside a sequence are consecutive"
        # Ends are kept as the sequence's last step and never crossed.
        for end in (10, 20):
            if t0 <= end < t0 + 4:
                assert steps[-1] == end
        if t0 <= 10 < t0 + 4:
            assert terms[b, 10 - t0] == 1.0  # a termination: no bootstrap
        if t0 <= 20 < t0 + 4:
            assert terms[b, 20 - t0] == 0.0  # a truncation bootstraps
        # Never past the newest step (49) into empty slots.
        assert steps.max() <= 49
    inside = mask.astype(bool)
    assert (seq.expert_actions.numpy()[inside] == 0.5).all()
    assert (seq.behaviour_log_probs.numpy()[inside] == -1.0).all()


def test_sequences_never_cross_the_write_position_after_wraparound():
    # 30 steps into 16 slots: slots hold steps 14..29, the write position is at slot 14 (oldest = step 14).
    buf = filled(16, 1, 30)
    assert buf.full and buf.pos == 14
    obs, mask, _, _ = sequences(buf, n=5)
    starts = set()
    for b in range(len(obs)):
        valid = mask[b].astype(bool)
        steps = obs[b, valid, 0]
        starts.add(int(steps[0]))
        assert (np.diff(steps) == 1).all(), f"crossed the write position: {steps}"
        assert steps.max() <= 29 and steps.min() >= 14
        # A sequence is cut only by the data's end.
        assert valid.sum() == min(5, 29 - steps[0] + 1)
    assert starts == set(range(14, 30)), "every stored step is a possible start, across the wrap"


@pytest.mark.parametrize("size,steps,n_envs", [(100, 50, 1), (16, 30, 1), (16, 30, 2)])
def test_a_share_of_the_sequences_starts_at_the_newest_steps(size, steps, n_envs):
    """``recent=k, recent_fraction=f``: the first f of the batch starts at the k newest steps of each env
    (across the wrap), the rest anywhere; a window as large as the data changes nothing."""
    buf = filled(size, n_envs, steps)
    oldest = max(0, steps - size)
    np.random.seed(0)
    seq = buf.sample_sequences(4000, 3, recent=6, recent_fraction=0.25)
    obs, mask = seq.observations.numpy(), seq.mask.numpy()
    assert set(obs[:1000, 0, 0].astype(int)) == set(range(steps - 6, steps))
    assert set(obs[1000:, 0, 0].astype(int)) == set(range(oldest, steps))
    assert set(obs[:1000, 0, 1].astype(int)) == set(range(n_envs))
    for b in range(len(obs)):
        valid = mask[b].astype(bool)
        assert (np.diff(obs[b, valid, 0]) == 1).all() and obs[b, valid, 0].max() <= steps - 1
    np.random.seed(0)
    plain = buf.sample_sequences(100, 3).observations
    np.random.seed(0)
    assert (buf.sample_sequences(100, 3, recent=10_000, recent_fraction=1.0).observations == plain).all()


@pytest.mark.parametrize("size,steps,n_envs", [(100, 50, 1), (16, 30, 1), (16, 30, 2)])
def test_a_sequence_s_age_counts_the_steps_stored_after_its_start(size, steps, n_envs):
    # obs[0] is the step's time t, so the age is the newest step's t minus the start's, across the wrap.
    buf = filled(size, n_envs, steps)
    seq = sequences(buf, n=3)[3]
    assert (seq.ages.numpy() == (steps - 1) - seq.observations.numpy()[:, 0, 0]).all()
    assert set(seq.ages.numpy().astype(int)) == set(range(min(size, steps)))


def test_sequences_with_two_envs_stay_in_their_env():
    buf = filled(50, 2, 40, dones={(5, 1)}, timeouts={(8, 0)})
    obs, mask, _, _ = sequences(buf)
    envs = set()
    for b in range(len(obs)):
        valid = mask[b].astype(bool)
        env_ids = obs[b, valid, 1]
        assert (env_ids == env_ids[0]).all()
        envs.add(int(env_ids[0]))
        steps = obs[b, valid, 0]
        end = 5 if env_ids[0] == 1 else 8
        if steps[0] <= end < steps[0] + 4:
            assert steps[-1] == end
    assert envs == {0, 1}


def test_empty_buffer_and_unsupported_options():
    buf = CriticPI2ReplayBuffer(10, OBS, ACT, device="cpu")
    with pytest.raises(RuntimeError, match="empty"):
        buf.sample_sequences(4, 3)
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        CriticPI2ReplayBuffer(10, OBS, ACT, device="cpu", optimize_memory_usage=True, handle_timeout_termination=False)
