import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_criticpi2.rewards import KNOWN_TASKS


def random_transitions(env_id, n_steps=1500, seed=0):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    rows = []
    for _ in range(n_steps):
        action = env.action_space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rows.append((obs, action, next_obs, reward, terminated))
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    obs, actions, next_obs, rewards, terms = (np.array(x) for x in zip(*rows, strict=True))
    return obs, actions, next_obs, rewards, terms


@pytest.mark.parametrize("env_id", sorted(KNOWN_TASKS))
def test_known_reward_and_termination_match_the_env(env_id):
    obs, actions, next_obs, rewards, terms = random_transitions(env_id)
    task = KNOWN_TASKS[env_id]
    assert obs.shape[1] == task.obs_dim
    t = [th.as_tensor(x, dtype=th.float32) for x in (obs, actions, next_obs)]
    pred_reward = task.reward_fn(*t).numpy()
    pred_term = task.termination_fn(t[2]).numpy()
    assert terms.any() and (~terms).any(), "the random transitions must contain both outcomes"
    if "Double" in env_id:
        # The reward uses the unclipped joint velocities; the observation clips them to +-10.
        unclipped = (np.abs(next_obs[:, 6:8]) < 10).all(axis=1)
        assert unclipped.mean() > 0.5
        np.testing.assert_allclose(pred_reward[unclipped], rewards[unclipped], atol=2e-3)
    else:
        np.testing.assert_array_equal(pred_reward, rewards)
    np.testing.assert_array_equal(pred_term, terms)
    # The fused outcome the planner uses computes the same.
    fused_reward, fused_term = task.outcome(*t)
    np.testing.assert_allclose(fused_reward.numpy(), pred_reward, atol=1e-5)
    np.testing.assert_array_equal(fused_term.numpy(), pred_term)
    # In float64 too (the functions keep a copy of their constants per dtype and device).
    reward64, term64 = task.outcome(*(x.double() for x in t))
    assert reward64.dtype == th.float64
    np.testing.assert_allclose(reward64.numpy(), pred_reward, atol=1e-4)
    np.testing.assert_array_equal(term64.numpy(), pred_term)
