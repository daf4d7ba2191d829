"""``benchmarks/pendulum_critic_refit.py``: a checkpoint's data, the refit critic's targets, its error against the truth."""

import benchmark_scripts
import numpy as np
import pytest
import torch as th
from fast_settings import FAST

from sb3_criticpi2 import CriticPI2


@pytest.fixture(scope="module")
def refit():
    return benchmark_scripts.load("pendulum_critic_refit")


def pendulum_model(**kwargs) -> CriticPI2:
    return CriticPI2("MlpPolicy", "Pendulum-v1", seed=0, **{**FAST, **kwargs})


def test_a_checkpoint_reads_the_steps_it_was_trained_on(refit, tmp_path):
    model = pendulum_model()
    model.learn(100)
    model.save(tmp_path / "at_100")
    model.save_replay_buffer(tmp_path / "buffer_100")
    model.learn(50, reset_num_timesteps=False)
    model.save(tmp_path / "at_150")
    model.save_replay_buffer(tmp_path / "buffer_150")

    checkpoint = refit.load_checkpoint(str(tmp_path / "at_100.zip"), str(tmp_path / "buffer_150.pkl"))
    assert checkpoint.replay_buffer.size() == 100
    assert checkpoint.replay_buffer.observations[:100] == pytest.approx(model.replay_buffer.observations[:100])
    with pytest.raises(SystemExit, match="holds 100 steps per env, fewer than the checkpoint's 150"):
        refit.load_checkpoint(str(tmp_path / "at_150.zip"), str(tmp_path / "buffer_100.pkl"))


def test_a_checkpoint_with_other_critic_targets_or_of_another_env_is_refused(refit, tmp_path):
    pendulum_model(value_expansion=2).save(tmp_path / "imagined")
    with pytest.raises(SystemExit, match="n-step targets only"):
        refit.load_checkpoint(str(tmp_path / "imagined.zip"), str(tmp_path / "unread.pkl"))
    CriticPI2("MlpPolicy", "MountainCarContinuous-v0", seed=0, **FAST).save(tmp_path / "car")
    with pytest.raises(SystemExit, match=r"observations \(2,\) .* not Pendulum-v1's"):
        refit.load_checkpoint(str(tmp_path / "car.zip"), str(tmp_path / "unread.pkl"))


def test_the_refit_critic_reaches_the_n_step_fixed_point(refit):
    """One state, reward -1 at every step, no end: V = -1 / (1 - gamma) = -2 for gamma 0.5, whatever n."""
    model = pendulum_model(gamma=0.5, learning_rate=1e-2, batch_size=16)
    buffer = model.replay_buffer
    obs = np.array([[0.3, -0.2, 0.5]], dtype=np.float32)
    for _ in range(40):
        buffer.add(obs, obs, np.zeros((1, 1), dtype=np.float32), np.array([-1.0]), np.array([False]), [{}])
    critic = refit.refit_critic(model, vtrace_steps=3, updates=600, seed=0)
    with th.no_grad():
        # Without the bootstrap the 3-step return is -1.75; with gamma^n misapplied, another value.
        assert float(critic.bounded(th.as_tensor(obs))) == pytest.approx(-2.0, abs=0.1)


def test_tied_values_share_their_rank():
    fidelity = benchmark_scripts.load("planner_score_fidelity")
    assert fidelity.ranks(np.array([3.0, 1.0, 3.0, 2.0])) == pytest.approx([2.5, 0.0, 2.5, 1.0])
    # Ties ranked apart by their order would give 0.5 here.
    assert fidelity.spearman(np.array([1.0, 1.0, 2.0]), np.array([2.0, 1.0, 3.0])) == pytest.approx(np.sqrt(3) / 2)


def test_the_critic_error_reads_the_bottom_and_the_top():
    optimum = benchmark_scripts.load("pendulum_optimum")
    grid = optimum.ValueGrid(41, gamma=0.9)
    theta, omega = np.meshgrid(grid.thetas, grid.omegas, indexing="ij")
    bottom = (np.abs(theta) > np.pi - 0.6) & (np.abs(omega) < 2.0)
    low_at_the_bottom = grid.values[0] - 50.0 * bottom
    components = benchmark_scripts.load("pendulum_components")
    row = components.critic_error(low_at_the_bottom, grid)
    assert row["error_bottom"] == pytest.approx(-50.0) and row["error_top"] == pytest.approx(0.0)
    assert row["rank_correlation_bottom"] == pytest.approx(1.0)  # a shift keeps the order there
    assert components.critic_error(grid.values[0], grid)["rank_correlation"] == pytest.approx(1.0)


def test_the_data_reports_which_starts_at_the_bottom_swing_up(refit):
    """Real Pendulum-v1 episodes from the bottom: zero torque stays there, the grid's controller swings up."""
    import gymnasium as gym

    optimum = benchmark_scripts.load("pendulum_optimum")
    controller = optimum.GridController(optimum.ValueGrid(41, gamma=0.975))
    model = pendulum_model()
    env = gym.make("Pendulum-v1")
    first_top = None
    for policy, steps in (("still", 200), ("controller", 200), ("still", 50)):  # the last episode unfinished
        env.reset(seed=0)
        env.unwrapped.state = np.array([np.pi, 0.0])
        obs = env.unwrapped._get_obs()
        for t in range(steps):
            action = controller.predict(obs[None])[0][0] if policy == "controller" else np.zeros(1, dtype=np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            theta = np.arctan2(next_obs[1], next_obs[0])
            if policy == "controller" and first_top is None and abs(theta) < 0.3 and abs(next_obs[2]) < 1.0:
                first_top = t + 1  # the index of the episode's first observation at the top
            model.replay_buffer.add(
                obs[None],
                next_obs[None],
                action[None],
                np.array([reward]),
                np.array([terminated or truncated]),
                [{"TimeLimit.truncated": truncated and not terminated}],
            )
            obs = next_obs
    assert first_top is not None and 20 < first_top < 150

    rows = refit.swing_ups(model)
    assert [(r["start"], r["hard_start"], r["steps_to_top"]) for r in rows] == [
        (0, True, -1),
        (200, True, first_top),
        (400, True, -1),
    ]
    assert rows[0]["bottom_steps"] == 200 and rows[2]["bottom_steps"] == 50
    assert 0 < rows[1]["bottom_steps"] < first_top
    (line,) = refit.swing_up_summary(rows, block=1000)
    assert line == {
        "first_step": 0,
        "episodes": 3,
        "hard_starts": 3,
        "hard_starts_swung_up": 1,
        "bottom_steps": 250 + rows[1]["bottom_steps"],
        "bottom_steps_swung_up": rows[1]["bottom_steps"],
    }
    assert [line["episodes"] for line in refit.swing_up_summary(rows, block=200)] == [1, 1, 1]
