"""The learned models on new data: the reward and termination heads on an env whose episodes end by falling, the dynamics."""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from sb3_criticpi2 import CriticPI2

ENV = "Hopper-v5"


@pytest.fixture(scope="module")
def hopper_model(tmp_path_factory):
    th.set_num_threads(1)
    model = CriticPI2(
        "MlpPolicy",
        ENV,
        reward_model="learned",
        learning_starts=1500,
        train_freq=500,
        gradient_steps=300,
        seed=0,
    )
    folder = tmp_path_factory.mktemp("hopper_logs")
    model.set_logger(configure(str(folder), ["csv"]))
    model.learn(3_000, log_interval=1)
    return model, folder


def fresh_transitions(n_steps: int, seed: int) -> tuple[np.ndarray, ...]:
    """
    Random-action transitions of new episodes, seeded.

    :return: observations, actions, next observations, rewards and whether the step fell (terminated)
    """
    env = gym.make(ENV)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rows = []
    for _ in range(n_steps):
        action = env.action_space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rows.append((obs, action, next_obs, reward, terminated))
        obs = env.reset()[0] if terminated or truncated else next_obs
    *arrays, fell = (np.array(x) for x in zip(*rows, strict=True))
    return (*(a.astype(np.float32) for a in arrays), fell)


def test_the_learned_termination_fires_on_hoppers_falls(hopper_model):
    model, _ = hopper_model
    assert model.policy.reward_model.learns_terminations
    _, _, next_obs, _, fell = fresh_transitions(3_000, seed=123)
    assert fell.sum() >= 50, "random Hopper episodes end by falling"
    with th.no_grad():
        predicted = model.policy.reward_model.terminated(th.as_tensor(next_obs)).numpy()
    recall = predicted[fell].mean()
    false_alarms = predicted[~fell].mean()
    assert recall >= 0.8, recall
    assert false_alarms <= 0.05, false_alarms


def test_the_learned_reward_beats_the_mean_on_new_steps(hopper_model):
    model, _ = hopper_model
    o, a, n, r, _ = fresh_transitions(500, seed=7)
    with th.no_grad():
        predicted = model.policy.reward_model.reward(th.as_tensor(o), th.as_tensor(a), th.as_tensor(n)).numpy()
    assert np.mean((predicted - r) ** 2) / np.var(r) < 0.3


def test_held_out_errors_reach_the_logger(hopper_model):
    model, folder = hopper_model
    assert model.held_out_model_errors() == {}, "the run ended on a round of updates: nothing is held out"
    log = (folder / "progress.csv").read_text().splitlines()
    header = log[0].split(",")
    for key in (
        "train/dynamics_heldout_rel_mse",
        "train/reward_heldout_rel_mse",
        "train/termination_heldout_accuracy",
        "train/termination_heldout_recall",
    ):
        column = header.index(key)
        values = [float(row.split(",")[column]) for row in log[1:] if row.split(",")[column]]
        assert values and all(0.0 <= v < np.inf for v in values), key


class StopAt(BaseCallback):
    """Stop collecting at ``n_steps`` env steps, before the next round of updates."""

    def __init__(self, n_steps: int):
        super().__init__()
        self.n_steps = n_steps

    def _on_step(self) -> bool:
        return self.num_timesteps < self.n_steps


def test_known_rewards_score_the_dynamics_model_on_held_out_steps():
    """Only the dynamics model is learned: its held-out error is the normalised-delta MSE (eq. 12), by hand."""
    th.set_num_threads(1)
    model = CriticPI2("MlpPolicy", "InvertedPendulum-v5", learning_starts=100, train_freq=100, gradient_steps=50, seed=0)
    untrained = copy.deepcopy(model.policy.dynamics)
    model.learn(1_000, callback=StopAt(350))  # rounds at 200 and 300: the steps stored since are held out
    errors = model.held_out_model_errors()
    assert set(errors) == {"dynamics_heldout_rel_mse"}

    buffer = model.replay_buffer
    obs, actions, next_obs = (
        th.as_tensor(x[300 : buffer.pos, 0], dtype=th.float32)
        for x in (buffer.observations, buffer.actions, buffer.next_observations)
    )
    delta_std = model.policy.dynamics.delta_normalizer.std  # as set at the last round

    def rel_mse(dynamics) -> float:
        with th.no_grad():
            return float((((dynamics(obs, actions) - next_obs) / delta_std) ** 2).mean())

    assert errors["dynamics_heldout_rel_mse"] == pytest.approx(rel_mse(model.policy.dynamics), rel=1e-4)
    untrained.delta_normalizer.load_state_dict(model.policy.dynamics.delta_normalizer.state_dict())
    untrained.obs_normalizer = model.policy.dynamics.obs_normalizer
    assert errors["dynamics_heldout_rel_mse"] < 0.05 * rel_mse(untrained), "100 updates learn the pendulum's steps"


def test_a_loaded_model_holds_nothing_out_of_a_buffer_it_did_not_fill(hopper_model, tmp_path):
    model, _ = hopper_model
    model._held_out_start = 100  # as if 100 steps of its own buffer were stored after the last round
    assert model.held_out_model_errors()
    model.save(tmp_path / "hopper")
    loaded = CriticPI2.load(tmp_path / "hopper", env=gym.make(ENV))  # an empty buffer of its own
    assert not hasattr(loaded, "_held_out_start") and loaded.held_out_model_errors() == {}


def test_the_termination_classifier_waits_for_a_termination(tmp_path):
    """Off (predicting none, untrained) until the data holds a termination; the switch is saved."""
    model = CriticPI2("MlpPolicy", ENV, reward_model="learned", learning_starts=50, train_freq=50, gradient_steps=2, seed=0)
    head = model.policy.reward_model
    assert not head.learns_terminations
    falls = th.as_tensor(fresh_transitions(200, seed=1)[2])
    assert not head.terminated(falls).any(), "an untrained classifier that is off predicts nothing"
    model.save(tmp_path / "off")
    assert not CriticPI2.load(tmp_path / "off").policy.reward_model.learns_terminations
    before = [p.clone() for p in head.termination_net.parameters()]
    model.learn(60)  # Hopper's random first episode falls within 60 steps (about 20-40 steps)
    assert model.replay_buffer.dones[: model.replay_buffer.size()].any()
    assert head.learns_terminations and "train/termination_loss" in model.logger.name_to_value
    assert any(not th.equal(a, b) for a, b in zip(before, head.termination_net.parameters(), strict=True))
    model.save(tmp_path / "on")
    assert CriticPI2.load(tmp_path / "on").policy.reward_model.learns_terminations
    # A state dict saved before the switch existed loads as always on, as it was trained.
    state = {k: v for k, v in head.state_dict().items() if k != "terminations_learned"}
    head.terminations_learned.fill_(False)
    head._terminations_learned = False
    head.load_state_dict(state)
    assert head.learns_terminations
