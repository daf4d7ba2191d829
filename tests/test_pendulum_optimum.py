"""The dynamic-programming controller of ``benchmarks/pendulum_optimum.py`` against the real Pendulum-v1."""

import benchmark_scripts
import gymnasium as gym
import numpy as np
import pytest


@pytest.fixture(scope="module")
def optimum():
    return benchmark_scripts.load("pendulum_optimum")


def test_its_transition_and_reward_are_pendulums(optimum):
    env = gym.make("Pendulum-v1").unwrapped
    rng = np.random.default_rng(0)
    for _ in range(200):
        theta, omega = rng.uniform(-4.0, 4.0), rng.uniform(-8.0, 8.0)
        u = rng.uniform(-3.0, 3.0)  # beyond the bound too: both clip it
        env.reset(seed=0)
        env.state = np.array([theta, omega])
        obs, reward, *_ = env.step(np.array([u], dtype=np.float32))
        next_theta, next_omega, expected = optimum.step(np.array(theta), np.array(omega), np.array(u))
        assert reward == pytest.approx(float(expected), rel=1e-5, abs=1e-5)
        assert obs == pytest.approx([np.cos(next_theta), np.sin(next_theta), next_omega], abs=1e-5)


def test_its_controller_swings_the_pendulum_up_from_the_bottom(optimum):
    grid = optimum.ValueGrid(81)
    controller = optimum.GridController(grid)
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    env.unwrapped.state = np.array([np.pi, 0.0])  # hanging down, at rest: the hardest start
    obs = np.array([[-1.0, 0.0, 0.0]], dtype=np.float32)
    total, start = 0.0, True
    for _ in range(200):
        action, _ = controller.predict(obs, episode_start=np.array([start]))
        start = False
        next_obs, reward, *_ = env.step(action[0])
        obs, total = next_obs[None], total + reward
    theta = np.arctan2(obs[0, 1], obs[0, 0])
    assert abs(theta) < 0.1 and abs(obs[0, 2]) < 0.1  # upright and still at the end
    # The torque (2) is below what holds the pole level (m g l / 2 = 5): it must pump. From rest at the
    # bottom this grid's swing-up costs 315 (a grid of 101 points 312); one that waits or pumps
    # badly costs far more (doing nothing: about 1,970).
    assert -330.0 < total < -300.0
    assert grid.values[0][0, len(grid.omegas) // 2] == pytest.approx(total, rel=0.03)  # what it expects


def test_its_evaluation_envs_start_where_the_zoos_do(optimum, tmp_path):
    import argparse

    from rl_zoo3.exp_manager import ExperimentManager

    manager = ExperimentManager(argparse.Namespace(), "sac", "Pendulum-v1", str(tmp_path), seed=3, n_eval_envs=5)
    zoo = manager.create_envs(5, eval_env=True, no_log=True)
    ours = optimum.evaluation_envs(3, 5)
    for _ in range(3):  # an evaluation's reset, then the auto-resets of a whole episode
        assert ours.reset() == pytest.approx(zoo.reset())
        for _ in range(200):
            ours_obs, *_ = ours.step(np.ones((5, 1), dtype=np.float32))
            zoo_obs, *_ = zoo.step(np.ones((5, 1), dtype=np.float32))
        assert ours_obs == pytest.approx(zoo_obs)  # the starts drawn when the episodes end


def test_the_swapped_in_truth_is_pendulums(optimum):
    import torch as th

    components = benchmark_scripts.load("pendulum_components")
    env = gym.make("Pendulum-v1").unwrapped
    rng = np.random.default_rng(1)
    for _ in range(50):
        theta, omega, action = rng.uniform(-np.pi, np.pi), rng.uniform(-8.0, 8.0), rng.uniform(-1.0, 1.0)
        env.reset(seed=0)
        env.state = np.array([theta, omega])
        obs = th.tensor([[np.cos(theta), np.sin(theta), omega]], dtype=th.float64)
        next_obs, reward, *_ = env.step(np.array([2.0 * action], dtype=np.float32))  # normalised [-1, 1] -> [-2, 2]
        a = th.tensor([[action]], dtype=th.float64)
        assert components.true_dynamics(obs, a)[0].numpy() == pytest.approx(next_obs, abs=1e-5)
        r, done = components.true_outcome(obs, a, components.true_dynamics(obs, a))
        assert float(r[0]) == pytest.approx(reward, abs=1e-4) and not bool(done[0])
    grid = optimum.ValueGrid(41, gamma=0.9)
    value = components.grid_value(grid)(th.tensor([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]))
    assert value[0] > value[1]  # upright and still is worth more than hanging down
    assert float(value[0]) == pytest.approx(0.0, abs=1.0)  # and costs next to nothing


def test_it_refuses_runs_whose_evaluations_started_elsewhere(optimum, tmp_path):
    run = tmp_path / "criticpi2" / "Pendulum-v1_1"
    (run / "Pendulum-v1").mkdir(parents=True)
    np.savez(run / "evaluations.npz", results=np.zeros((2, 5)))
    args = (  # as rl-zoo3 writes them: an OrderedDict's pairs
        "!!python/object/apply:collections.OrderedDict\n"
        "- - - eval_episodes\n    - 5\n  - - n_eval_envs\n    - {}\n  - - seed\n    - 3\n"
    )
    (run / "Pendulum-v1" / "args.yml").write_text(args.format(5))
    assert list(optimum.runs_in(str(tmp_path), 5, 5)) == [("criticpi2", 3)]
    (run / "Pendulum-v1" / "args.yml").write_text(args.format(1))  # one eval env: other starts
    with pytest.raises(SystemExit, match="5 episodes on 1 envs"):
        optimum.runs_in(str(tmp_path), 5, 5)
