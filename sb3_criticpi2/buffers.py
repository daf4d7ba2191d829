"""Replay buffer that also stores the planner's expert actions and behaviour log-probs, with a sequence sampler."""

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize


class SequenceSamples(NamedTuple):
    """A batch of replay sequences of length ``n``; every field but ``ages`` is (batch, n, ...)."""

    observations: th.Tensor  # (batch, n, obs_dim)
    actions: th.Tensor  # executed, normalised to [-1, 1]: (batch, n, act_dim)
    expert_actions: th.Tensor  # planner output before exploration noise: (batch, n, act_dim)
    behaviour_log_probs: th.Tensor  # log mu(a_exec | s): (batch, n)
    next_observations: th.Tensor  # (batch, n, obs_dim)
    rewards: th.Tensor  # (batch, n)
    terminations: th.Tensor  # 1 where next_obs is terminal, 0 at truncations: (batch, n)
    mask: th.Tensor  # 1 for steps inside the sequence: (batch, n)
    ages: th.Tensor  # steps of the same env stored after each sequence's first step: (batch,)


class CriticPI2ReplayBuffer(ReplayBuffer):
    """
    SB3 ``ReplayBuffer`` with two more arrays, the expert action ``a*`` the planner chose and the
    log-probability ``log mu(a_exec|s)`` of the executed action under the behaviour policy, and
    :meth:`sample_sequences` for V-trace.

    :param buffer_size: Max number of transitions (over all envs)
    :param observation_space: Observation space
    :param action_space: Action space
    :param device: PyTorch device
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported (sequences need separate next observations)
    :param handle_timeout_termination: Must be True: truncations bootstrap, terminations do not
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ):
        if optimize_memory_usage or not handle_timeout_termination:
            raise ValueError("CriticPI2ReplayBuffer needs optimize_memory_usage=False and handle_timeout_termination=True")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, True)
        self.expert_actions = np.zeros_like(self.actions)
        self.behaviour_log_probs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        # Filled by the algorithm just before ``add`` (``add`` keeps SB3's signature).
        self._pending_expert: np.ndarray | None = None
        self._pending_log_prob: np.ndarray | None = None
        # Sequence sampling draws from numpy's global generator (seeded by the algorithm, as SB3's
        # buffers do) until the buffer is pickled (``save_replay_buffer``): the pickle keeps that
        # generator's state, and a loaded buffer draws from its own copy of it, so a run resumed from
        # a checkpoint draws the same minibatches as one that never stopped.
        self.rng: np.random.RandomState | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if state["rng"] is None:
            generator = np.random.RandomState()
            generator.set_state(np.random.get_state())
            state["rng"] = generator
        return state

    def set_pending(self, expert_actions: np.ndarray, behaviour_log_probs: np.ndarray) -> None:
        """
        Give the expert actions and behaviour log-probs of the transition the next ``add`` stores.

        :param expert_actions: (n_envs, act_dim), normalised to [-1, 1]
        :param behaviour_log_probs: (n_envs,)
        """
        self._pending_expert = np.asarray(expert_actions, dtype=np.float32).reshape(self.n_envs, self.action_dim)
        self._pending_log_prob = np.asarray(behaviour_log_probs, dtype=np.float32).reshape(self.n_envs)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """
        Store one transition per env (SB3's :meth:`ReplayBuffer.add`) with the planner's expert action and
        behaviour log-probability given by :meth:`set_pending` (the executed action and 0 without).

        :param obs: (n_envs, obs_dim)
        :param next_obs: (n_envs, obs_dim)
        :param action: (n_envs, action_dim) executed actions
        :param reward: (n_envs,)
        :param done: (n_envs,)
        :param infos: the envs' infos
        """
        pos = self.pos
        if self._pending_expert is None or self._pending_log_prob is None:
            # Plain SB3 usage (no planner information): the executed action is its own expert action,
            # and a deterministic behaviour policy is assumed (log-prob 0).
            self.expert_actions[pos] = np.asarray(action).reshape(self.n_envs, self.action_dim)
            self.behaviour_log_probs[pos] = 0.0
        else:
            self.expert_actions[pos] = self._pending_expert
            self.behaviour_log_probs[pos] = self._pending_log_prob
        self._pending_expert = self._pending_log_prob = None
        super().add(obs, next_obs, action, reward, done, infos)

    def size(self) -> int:
        """:return: the number of stored steps per env."""
        return self.buffer_size if self.full else self.pos

    def sample_sequences(
        self,
        batch_size: int,
        n: int,
        env: VecNormalize | None = None,
        recent: int | None = None,
        recent_fraction: float = 0.0,
    ) -> SequenceSamples:
        """
        Sample ``batch_size`` sequences of up to ``n`` consecutive steps of one env each.

        A sequence ends (mask 0 afterwards) after a termination or a time-limit truncation (the step
        itself stays in), and never runs past the newest stored step, so it never crosses the write
        position into older data. Start indices are uniform over stored steps and envs; with
        ``recent``, the first ``round(recent_fraction * batch_size)`` of them are uniform over the
        ``recent`` newest steps of each env instead.

        :param batch_size: number of sequences
        :param n: maximum sequence length
        :param env: optional ``VecNormalize`` to normalise observations and rewards
        :param recent: size of the window of newest steps per env (None: no window)
        :param recent_fraction: share of the sequences that start in that window
        :return: the sequences
        """
        upper = self.size()
        if upper == 0:
            raise RuntimeError("Cannot sample from an empty replay buffer")
        rng = np.random if self.rng is None else self.rng
        starts = rng.randint(0, upper, size=batch_size)  # (batch,)
        if recent is not None and recent < upper:
            n_recent = round(recent_fraction * batch_size)
            # k steps back from the write position, k in [1, recent]: the newest steps, across a wrap.
            starts[:n_recent] = (self.pos - rng.randint(1, recent + 1, size=n_recent)) % self.buffer_size
        env_inds = rng.randint(0, self.n_envs, size=batch_size)  # (batch,)
        offsets = np.arange(n)  # (n,)
        inds = (starts[:, None] + offsets[None, :]) % self.buffer_size  # (batch, n)
        envs = env_inds[:, None]  # (batch, 1)

        # Steps after the newest one (index pos - 1) belong to older data or are empty.
        newer = (self.pos - 1 - starts) % self.buffer_size  # (batch,) stored steps after the start
        within_data = offsets[None, :] <= newer[:, None]  # (batch, n)
        ended = np.logical_or(self.dones[inds, envs], self.timeouts[inds, envs])  # (batch, n)
        # A step belongs to the sequence if no earlier step of it ended the episode.
        ended_before = np.cumsum(ended, axis=1) - ended  # (batch, n) count of ends strictly before
        mask = within_data & (ended_before == 0)

        terminations = self.dones[inds, envs] * (1.0 - self.timeouts[inds, envs])
        return SequenceSamples(
            observations=self.to_torch(self._normalize_obs(self.observations[inds, envs], env)),
            actions=self.to_torch(self.actions[inds, envs]),
            expert_actions=self.to_torch(self.expert_actions[inds, envs]),
            behaviour_log_probs=self.to_torch(self.behaviour_log_probs[inds, envs]),
            next_observations=self.to_torch(self._normalize_obs(self.next_observations[inds, envs], env)),
            rewards=self.to_torch(self._normalize_reward(self.rewards[inds, envs], env).astype(np.float32)),
            terminations=self.to_torch(terminations.astype(np.float32)),
            mask=self.to_torch(mask.astype(np.float32)),
            ages=self.to_torch(newer.astype(np.float32)),
        )
