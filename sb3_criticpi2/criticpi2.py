"""Critic PI2 (Fan, Ba, Guo, Hao): PI2 planning through a learned model, scored by a learned critic."""

import io
import math
import numbers
import os
import pathlib
import time
import zipfile
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import json_to_data
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, get_device, obs_as_tensor, polyak_update
from torch.nn import functional as F

from sb3_criticpi2.buffers import CriticPI2ReplayBuffer
from sb3_criticpi2.colored_noise import ColoredNoise
from sb3_criticpi2.discount import auto_arguments, discount_for_limit, episode_limit
from sb3_criticpi2.expectile import expectile_loss
from sb3_criticpi2.exploration import exploration_noise_for_limit
from sb3_criticpi2.planner import PlannerConfig, imagine_returns
from sb3_criticpi2.planning_networks import bf16_matmul, bf16_training_pays, check_bf16_supported, warn_without_onednn_path
from sb3_criticpi2.policies import CriticPI2Policy, gaussian_log_prob
from sb3_criticpi2.rewards import KNOWN_TASKS, RewardFn, TerminationFn
from sb3_criticpi2.value_gradient import value_gradient_for_action_dim
from sb3_criticpi2.vtrace import bootstrap_observations, nstep_targets, sequence_values, vtrace_targets

SelfCriticPI2 = TypeVar("SelfCriticPI2", bound="CriticPI2")

REWARD_MODELS = ("auto", "known", "learned")
# Steps per colored-noise sequence where the episode limit is not known.
COLORED_NOISE_LENGTH = 1000


def _schedule(name: str, value: Any, high: float = math.inf) -> Schedule:
    """
    :param name: the constructor argument, for the message
    :param value: a number in ``[0, high]`` or a schedule of the remaining progress
    :param high: largest allowed number
    :return: the value as a schedule
    """
    if not callable(value) and (isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 <= value <= high):
        raise ValueError(
            f"{name} must be a number in [0, {high}] or a schedule (a callable of the remaining progress), got "
            f"{value!r}; a zoo file's 'lin_0.5' is turned into a schedule by sb3_criticpi2.zoo.preprocess_schedules"
        )
    return FloatSchedule(value if callable(value) else float(value))


class CriticPI2(OffPolicyAlgorithm):
    """
    Critic PI2: model-based RL that plans every action with PI2 through a learned delta dynamics model,
    scoring imagined trajectories with an n-step TD return that bootstraps from a V-trace critic, and
    trains a fixed-variance Gaussian actor to imitate the planner's expert actions.

    Paper: Fan, Ba, Guo, Hao, "Critic PI2: Master Continuous Planning via Policy Improvement with Path
    Integrals and Deep Actor-Critic Reinforcement Learning".

    :param policy: The policy model to use (``"MlpPolicy"`` or ``CriticPI2Policy``)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate of every network (Adam), or a schedule of the progress remaining
    :param buffer_size: size of the replay buffer
    :param learning_starts: env steps of uniformly random actions before planning starts. As in SB3, the
        first updates come after the first ``train_freq`` round that ends with more than ``learning_starts``
        steps: with the defaults at step 500, so steps 250-499 are planned with untrained networks
        (``learning_starts=249`` trains at 250; measured no better, docs/algorithm.md)
    :param batch_size: minibatch size of every update
    :param tau: Polyak coefficient of the critic's target network
    :param gamma: discount factor of the critic and of the imagined trajectories; ``"auto"``: from the
        env's episode limit ``T``, ``clip(1 - 5 / T, 0.9, 0.99)``, and 0.99 without a limit
        (:mod:`sb3_criticpi2.discount`)
    :param train_freq: update the networks every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: updates after each ``train_freq`` (-1: as many as env steps collected)
    :param n_samples: K, planner candidates per env in the first iteration
    :param n_iterations: M, PI2 iterations per env step
    :param horizon: n, imagined steps before bootstrapping with V (eq. 13)
    :param temperature: lambda of the path-integral weights (eq. 7)
    :param init_std: sampling std of the first PI2 iteration, in the normalised action box
    :param std_decay: factor applied to the sampling std after each iteration
    :param sample_decay: factor applied to the number of candidates after each iteration (at least 2 are kept):
        the default 0.5 with ``std_decay=0.5`` scores 32, 16, 8 candidates, the same density per unit of a
        one-dimensional action as the interval shrinks (1.0: K every iteration)
    :param greedy: execute the best candidate seen over all iterations (the paper's keep-best) instead of the
        last iteration's path-integral mean (eqs. 6-9). False by default: with a critic whose errors decide
        the ranking, the best-scored candidate is partly the one with the largest error, and the mean
        averages it out (docs/results.md)
    :param use_critic: score with the n-step TD return + V; False: Monte Carlo over the horizon (ablation;
        the critic is then not trained either)
    :param open_loop: perturb and optimise whole action sequences of ``horizon`` steps (the PI2 baseline);
        False (Critic PI2): only the first action, the actor acting afterwards
    :param sampling: ``"gaussian"`` candidates around the mean, or ``"uniform"`` over the action box
        (random-shooting MPC)
    :param train_actor: train the actor by imitation of expert actions; False leaves it at its
        initialisation (ablation)
    :param actor_value_gradient: weight ``alpha`` of a second actor loss beside the imitation,
        ``-alpha Q(s, pi(s)) / mean |Q|`` with the one-step ``Q = r + gamma (1 - done) V(s')`` through the
        learned model (eq. 13 with n = 1; the batch's mean ``|Q|`` scales it, as in TD3+BC). Only the
        actor learns from it. 0: imitation only, as in the paper. ``"auto"`` (default): from the action
        dimension, 0 for one dimension and 2.5 for more (:mod:`sb3_criticpi2.value_gradient`)
    :param value_gradient_batch_size: run the value gradient on at most this many rows of each batch,
        every k-th with ``k = ceil(batch_size / value_gradient_batch_size)`` (each row costs the model,
        reward and critic a forward and a backward pass); None (default) or at least ``batch_size``:
        every row
    :param value_gradient_delay: run the value gradient on every ``d``-th update only, at ``d`` times
        its weight, so that it keeps its share of the actor's gradient at ``1 / d`` of its cost (TD3's
        ``policy_delay`` in spirit; the imitation runs on every update). 1 (default): every update
    :param model_delay: train the dynamics model and the learned reward and termination heads on every
        ``d``-th update only; the actor and the critic train on every update (TD3's ``policy_delay``,
        turned to the model). 1 (default): every update
    :param value_expansion: critic targets from ``k`` imagined steps instead of the replay sequence:
        from each batch state the actor's mean action runs ``k`` steps through the dynamics model, with
        the known or learned rewards and terminations, bootstrapped by the target critic (eq. 13 with
        the actor's actions; model-based value expansion, Feinberg et al. 2018). The critic then values
        the actor, not the exploring behaviour that collected the data. 0 (default): the data's V-trace
        targets (eq. 15)
    :param actor_std: the actor's fixed sigma, in the normalised action box
    :param exploration_noise: std of the Gaussian noise added to the expert action during training, in
        the normalised action box; a float, or a schedule of the remaining progress (1 at the start of
        ``learn``, 0 at its end) as for ``learning_rate``, e.g. SB3's ``LinearSchedule``. ``"auto"``:
        from the env's episode limit ``T``, ``0.5 * min(1, T / 200)`` at the start of ``learn`` falling
        linearly to 0 at its end, and 0.5 without a limit (:mod:`sb3_criticpi2.exploration`)
    :param exploration_noise_beta: colour of the exploration noise, the exponent of its power spectrum
        ``1 / f^beta`` (:mod:`sb3_criticpi2.colored_noise`): 0 (default) independent Gaussian steps, 1 pink
        noise, 2 red noise. The std per step stays ``exploration_noise``; one sequence per episode
    :param critic_expectile: ``tau`` of the critic's loss, in (0, 1): the critic fits the
        ``tau``-expectile of its targets (:mod:`sb3_criticpi2.expectile`; IQL's value loss). 0.5
        (default): the mean squared error of eq. 15. Above 0.5 the critic leans from the exploring
        behaviour's value towards that of its better draws
    :param critic_old_weight: weight, in (0, 1], of the critic's loss on the batch rows whose first step
        lies more than ``critic_old_age`` steps (per env) behind the newest stored one; the newer rows
        weigh 1 and the loss is the weighted mean (:func:`sb3_criticpi2.expectile.expectile_loss`). Old
        rows keep the states the critic has to value in view while the early, failing behaviour's
        targets count less. 1 (default): every row weighs the same, as in eq. 15
    :param critic_old_age: the age, in env steps per env, past which a row weighs ``critic_old_weight``
    :param bf16_training: hand the matrix products of an update (the losses' forward and backward
        passes) to oneDNN with bfloat16 inputs allowed (torch's ``mkldnn.matmul.fp32_precision = "bf16"``),
        accumulating in float32; the weights, the Adam state and the planner stay float32. Where oneDNN
        has bfloat16 kernels for it (CPUs with AMX) the inputs are rounded; elsewhere it computes in
        float32 (gradients within 1e-5 of MKL's on an AMD EPYC), and an update took 19-36 % less time
        there than with MKL's products (docs/benchmarks.md). CPU only, torch >= 2.9. False: MKL's float32
        products. "auto" (default): True on an AMD CPU where torch hands the products to oneDNN (AVX-512)
        and a probe finds them float32, so that only the kernels change, False elsewhere
        (:func:`sb3_criticpi2.planning_networks.bf16_training_pays`); ``bf16_training_active`` tells
        which
    :param vtrace_steps: length of the replay sequences used for V-trace targets
    :param recent_window: with ``recent_fraction``: a share of every training batch starts in the
        newest ``recent_window`` env steps per env, so the critic values the current planner rather
        than the mixture of all past policies, while the rest keeps older data in view. None: off
    :param recent_fraction: share of each batch drawn from the ``recent_window`` newest steps; a float in
        [0, 1], or a schedule of the remaining progress (as ``exploration_noise``)
    :param recent_growth: the window grows with the data: it spans
        ``max(recent_window, ceil(recent_growth * stored steps))`` newest steps (0: fixed size)
    :param rho_bar: truncation level of the V-trace importance weights
    :param c_bar: truncation level of the V-trace trace coefficients
    :param vtrace_target: target policy of V-trace: ``"actor"`` (the current actor, as in the paper) or
        ``"behaviour"`` (importance ratios of 1: n-step TD of the policy that collected the data, the planner)
    :param state_bound_margin: imagined states are clipped to the replay data's box widened by this
        fraction of its width on each side; None (default): no clipping
    :param bound_values: clip the critic's values, in the planner and in V-trace targets, to the
        discounted returns the replay rewards allow: an episode has at most one terminating step, so
        ``min(0, min r_alive) / (1 - gamma) + min(0, min r_end)`` up to the same with ``max``, where
        ``r_end`` are the rewards of terminating steps and ``r_alive`` the others
    :param reward_model: ``"auto"`` (known functions when the env id is registered, else learned),
        ``"known"`` (fail if there are none) or ``"learned"``. A learned termination head predicts
        none and is not trained until the replay data holds a termination (truncations do not count)
    :param reward_fn: your own ``r(s, a, s')`` on batched tensors in env units (needs ``termination_fn``)
    :param termination_fn: your own ``done(s')`` on batched tensors
    :param replay_buffer_class: replay buffer class (must derive from ``CriticPI2ReplayBuffer``)
    :param replay_buffer_kwargs: keyword arguments of the replay buffer
    :param policy_kwargs: additional arguments of the policy (``net_arch``, ``activation_fn``, ``plan_in_predict``)
    :param stats_window_size: window of episodes for the rollout statistics
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param verbose: 0 no output, 1 info, 2 debug
    :param seed: seed of every random generator (numpy, torch, planner, envs)
    :param device: device of the networks
    :param _init_setup_model: whether or not to build the networks on creation
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CriticPI2Policy}
    policy: CriticPI2Policy
    replay_buffer: CriticPI2ReplayBuffer

    def __init__(
        self,
        policy: str | type[CriticPI2Policy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 250,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float | str = "auto",
        train_freq: int | tuple[int, str] = 250,
        gradient_steps: int = 250,
        n_samples: int = 32,
        n_iterations: int = 3,
        horizon: int = 3,
        temperature: float = 0.1,
        init_std: float = 0.5,
        std_decay: float = 0.5,
        sample_decay: float = 0.5,
        greedy: bool = False,
        use_critic: bool = True,
        open_loop: bool = False,
        sampling: str = "gaussian",
        train_actor: bool = True,
        actor_value_gradient: float | str = "auto",
        value_gradient_batch_size: int | None = None,
        value_gradient_delay: int = 1,
        model_delay: int = 1,
        value_expansion: int = 0,
        actor_std: float = 0.1,
        exploration_noise: float | Schedule | str = "auto",
        exploration_noise_beta: float = 0.0,
        critic_expectile: float = 0.5,
        critic_old_weight: float = 1.0,
        critic_old_age: int = 2500,
        bf16_training: bool | str = "auto",
        vtrace_steps: int = 5,
        recent_window: int | None = None,
        recent_fraction: float | Schedule = 0.5,
        recent_growth: float = 0.0,
        rho_bar: float = 1.0,
        c_bar: float = 1.0,
        vtrace_target: str = "behaviour",
        state_bound_margin: float | None = None,
        bound_values: bool = False,
        reward_model: str = "auto",
        reward_fn: RewardFn | None = None,
        termination_fn: TerminationFn | None = None,
        replay_buffer_class: type[CriticPI2ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        if isinstance(gamma, str) and gamma != "auto":
            raise ValueError(f"gamma must be a number or 'auto' (from the episode limit), got {gamma!r}")
        if isinstance(exploration_noise, str) and exploration_noise != "auto":
            raise ValueError(
                f"exploration_noise must be a number, a schedule or 'auto' (from the episode limit), got "
                f"{exploration_noise!r}; a zoo file's 'lin_0.5' is turned into a schedule by "
                "sb3_criticpi2.zoo.preprocess_schedules"
            )
        check_number("exploration_noise_beta", exploration_noise_beta, high=2.0, meaning="0 white, 1 pink, 2 red")
        if (
            isinstance(critic_expectile, bool)
            or not isinstance(critic_expectile, numbers.Real)
            or not 0 < critic_expectile < 1
        ):
            raise ValueError(
                f"critic_expectile must be a number in (0, 1) (0.5: the mean squared error), got {critic_expectile!r}"
            )
        if (
            isinstance(critic_old_weight, bool)
            or not isinstance(critic_old_weight, numbers.Real)
            or not 0 < critic_old_weight <= 1
        ):
            raise ValueError(
                f"critic_old_weight must be a number in (0, 1] (1: old steps weigh as much as new), got {critic_old_weight!r}"
            )
        check_count("critic_old_age", critic_old_age, meaning="env steps per env past which a step is old")
        check_bf16_training(bf16_training, get_device(device))
        if actor_value_gradient != "auto":
            check_number("actor_value_gradient", actor_value_gradient, meaning="0: imitation only, or 'auto'")
        check_optional_count("value_gradient_batch_size", value_gradient_batch_size, meaning="None: every row")
        check_count("value_gradient_delay", value_gradient_delay, meaning="1: every update")
        check_count("model_delay", model_delay, meaning="1: every update")
        if not (is_count(value_expansion) or (type(value_expansion) is int and value_expansion == 0)):
            raise ValueError(
                f"value_expansion must be an int >= 0 (imagined steps; 0: the data's targets), got {value_expansion!r}"
            )
        if env is not None:
            env = maybe_make_env(env, verbose)
            check_spaces(env.observation_space, env.action_space)  # before SB3 wraps anything
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=None,
            replay_buffer_class=replay_buffer_class or CriticPI2ReplayBuffer,
            replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            support_multi_env=True,
            supported_action_spaces=(spaces.Box,),
        )
        self.n_samples = n_samples
        self.n_iterations = n_iterations
        self.horizon = horizon
        self.temperature = temperature
        self.init_std = init_std
        self.std_decay = std_decay
        self.sample_decay = sample_decay
        self.greedy = greedy
        self.use_critic = use_critic
        self.open_loop = open_loop
        self.sampling = sampling
        self.train_actor = train_actor
        self.actor_value_gradient = actor_value_gradient
        self.value_gradient_batch_size = value_gradient_batch_size
        self.value_gradient_delay = value_gradient_delay
        self.model_delay = model_delay
        self.value_expansion = value_expansion
        self.actor_std = actor_std
        self.exploration_noise = exploration_noise
        self.exploration_noise_beta = exploration_noise_beta
        self.critic_expectile = float(critic_expectile)
        self.critic_old_weight = float(critic_old_weight)
        self.critic_old_age = critic_old_age
        self.bf16_training = bf16_training
        self.vtrace_steps = vtrace_steps
        self.recent_window = recent_window
        self.recent_fraction = recent_fraction
        self.recent_growth = recent_growth
        self.rho_bar = rho_bar
        self.c_bar = c_bar
        self.vtrace_target = vtrace_target
        self.state_bound_margin = state_bound_margin
        self.bound_values = bound_values
        self.reward_model = reward_model
        self.reward_fn = reward_fn
        self.termination_fn = termination_fn
        self.outcome_fn = None  # the registered fused (reward, termination), when known
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ set-up

    def planner_config(self) -> PlannerConfig:
        """:return: the planner settings given to the policy."""
        return PlannerConfig(
            n_samples=self.n_samples,
            n_iterations=self.n_iterations,
            horizon=self.horizon,
            temperature=self.temperature,
            init_std=self.init_std,
            std_decay=self.std_decay,
            sample_decay=self.sample_decay,
            greedy=self.greedy,
            use_critic=self.use_critic,
            open_loop=self.open_loop,
            sampling=self.sampling,
        )

    def _env_id(self) -> str | None:
        if self.env is None:
            return None
        try:
            spec = self.env.get_attr("spec", indices=[0])[0]
        except AttributeError:
            return None
        return None if spec is None else spec.id

    def _resolve_reward(self) -> None:
        """Pick known or learned reward/termination (``reward_model``), once, before any training work."""
        if self.reward_model not in REWARD_MODELS:
            raise ValueError(f"reward_model must be one of {REWARD_MODELS}, got {self.reward_model!r}")
        if (self.reward_fn is None) != (self.termination_fn is None):
            raise ValueError("Give both reward_fn and termination_fn, or neither")
        if self.reward_fn is not None:
            self.reward_model = "known"
            return
        if self.reward_model == "learned":
            return
        env_id = self._env_id()
        task = KNOWN_TASKS.get(env_id) if env_id is not None else None
        if task is None:
            if self.reward_model == "known":
                raise ValueError(
                    f"reward_model='known' but no reward/termination functions are registered for env id {env_id!r}; "
                    f"registered: {sorted(KNOWN_TASKS)}. Pass reward_fn/termination_fn or use reward_model='learned'."
                )
            self.reward_model = "learned"
            return
        obs_dim = int(np.prod(self.observation_space.shape))
        if obs_dim != task.obs_dim:
            raise ValueError(
                f"The known reward of {env_id} expects observations of size {task.obs_dim}, "
                f"but the observation space has shape {self.observation_space.shape}"
            )
        self.reward_fn, self.termination_fn, self.outcome_fn = task.reward_fn, task.termination_fn, task.outcome_fn
        self.reward_model = "known"

    def _check_vec_normalize(self) -> None:
        vec_normalize = self._vec_normalize_env
        if (
            self.reward_model == "known"
            and vec_normalize is not None
            and (vec_normalize.norm_obs or vec_normalize.norm_reward)
        ):
            raise ValueError(
                "Known reward/termination functions work on raw observations and rewards, but the env is wrapped in "
                "VecNormalize(norm_obs or norm_reward). Drop VecNormalize (CriticPI2 normalises its network inputs itself) "
                "or use reward_model='learned'."
            )

    def _setup_model(self) -> None:
        # A loaded model brings its numbers; "auto" follows the env's episode limit.
        auto = tuple(name for name in ("gamma", "exploration_noise") if isinstance(getattr(self, name), str))
        if auto:
            if self.env is None:
                raise ValueError(
                    f"{auto_arguments(auto)} the env's episode limit: give an env, or {' and '.join(auto)} as values"
                )
            limit = episode_limit(self.env, auto)
            if "gamma" in auto:
                self.gamma = discount_for_limit(limit)
                if self.verbose >= 1:
                    print(f"CriticPI2: gamma = {self.gamma:g} from the episode limit {limit}")
            if "exploration_noise" in auto:
                self.exploration_noise = exploration_noise_for_limit(limit)
                if self.verbose >= 1:
                    start = self.exploration_noise.start
                    print(f"CriticPI2: exploration noise {start:g} falling to 0 over learn(), from the episode limit {limit}")
        if isinstance(self.actor_value_gradient, str):  # "auto", checked in __init__
            self.actor_value_gradient = value_gradient_for_action_dim(int(np.prod(self.action_space.shape)))
            if self.verbose >= 1:
                print(f"CriticPI2: actor_value_gradient = {self.actor_value_gradient:g} from the action dimension")
        if self.vtrace_target not in ("actor", "behaviour"):
            raise ValueError(f"vtrace_target must be 'actor' or 'behaviour', got {self.vtrace_target!r}")
        check_bf16_training(self.bf16_training, self.device)  # again for a loaded model, on its device
        self.bf16_training_active = (
            bf16_training_pays(self.device) if self.bf16_training == "auto" else bool(self.bf16_training)
        )  # resolved on the machine the model runs on, also for a loaded one
        if self.bf16_training == "auto" and self.verbose >= 1:
            origin = "oneDNN's float32 products on AMD with AVX-512"
            print(f"CriticPI2: bf16_training = {self.bf16_training_active} from the CPU ({origin})")
        if self.bf16_training is True and self.device.type == "cpu":
            warn_without_onednn_path("bf16_training=True", keeps="an update")
        window = self.recent_window
        check_optional_count("recent_window", window, meaning="env steps per env; None: no window")
        self.recent_fraction_schedule = _schedule("recent_fraction", self.recent_fraction, high=1.0)
        if not 0.0 <= self.recent_growth <= 1.0:
            raise ValueError(f"recent_growth must be in [0, 1], got {self.recent_growth!r}")
        if self.recent_growth > 0 and window is None:
            raise ValueError("recent_growth grows the recent window: set recent_window too (its smallest size)")
        self.exploration_noise_schedule = _schedule("exploration_noise", self.exploration_noise)
        check_number("exploration_noise_beta", self.exploration_noise_beta, high=2.0, meaning="0 white, 1 pink, 2 red")
        self._colored_noise = None
        if self.exploration_noise_beta > 0:
            act_dim = int(np.prod(self.action_space.shape))
            length = self._colored_noise_length()
            self._colored_noise = ColoredNoise(float(self.exploration_noise_beta), self.n_envs, act_dim, length)
        check_spaces(self.observation_space, self.action_space)
        self._resolve_reward()
        self._check_vec_normalize()
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        if not issubclass(self.replay_buffer_class, CriticPI2ReplayBuffer):  # type: ignore[arg-type]
            raise ValueError(f"replay_buffer_class must derive from CriticPI2ReplayBuffer, got {self.replay_buffer_class}")
        if self.replay_buffer is None:
            self.replay_buffer = self.replay_buffer_class(  # type: ignore[misc]
                self.buffer_size,
                self.observation_space,
                self.action_space,
                device=self.device,
                n_envs=self.n_envs,
                **self.replay_buffer_kwargs,
            )
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space,
            self.action_space,
            self.lr_schedule,
            actor_std=self.actor_std,
            planner=self.planner_config(),
            gamma=self.gamma,
            reward_fn=self.reward_fn,
            termination_fn=self.termination_fn,
            outcome_fn=self.outcome_fn,
            **self.policy_kwargs,
        )
        self.policy = self.policy.to(self.device)
        self.policy.check_device()
        # The planner's seed is kept with the model, so deterministic actions survive save/load
        # also for an unseeded model (which draws one from numpy's global generator).
        if getattr(self, "planner_seed", None) is None:
            self.planner_seed = self.seed if self.seed is not None else int(np.random.randint(2**31 - 1))
        self.policy.seed(self.planner_seed)
        # Saved with the model (a torch variable), so a resumed run continues the same noise stream.
        self.planner_generator_state = self.policy.generator.get_state()
        self._convert_train_freq()

    def _colored_noise_length(self) -> int:
        """
        :return: steps per colored-noise sequence: the envs' episode limit where they share one, else
            ``COLORED_NOISE_LENGTH`` (a sequence restarts at every episode's end either way)
        """
        if self.env is None:
            return COLORED_NOISE_LENGTH
        try:
            limit = episode_limit(self.env)
        except ValueError:  # different limits
            return COLORED_NOISE_LENGTH
        return max(2, limit) if limit is not None else COLORED_NOISE_LENGTH

    def set_random_seed(self, seed: int | None = None) -> None:
        """
        Seed python, numpy (and so the replay buffer's sequence sampler), torch, the action space and
        the planner's own generator.

        :param seed: the seed
        """
        super().set_random_seed(seed)
        if seed is not None and getattr(self, "policy", None) is not None:
            self.planner_seed = seed
            self.policy.seed(seed)

    # ------------------------------------------------------------ collection

    def _sample_action(
        self,
        learning_starts: int,
        action_noise: Any = None,
        n_envs: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """
        Plan the expert action ``a*`` for every env, add Gaussian exploration noise and hand ``a*`` and
        ``log mu(a_exec|s)`` to the replay buffer for the next stored transition.

        :return: the action for the env (env units) and the normalised action to store
        """
        act_dim = int(np.prod(self.action_space.shape))
        if self.num_timesteps < learning_starts:
            executed = np.random.uniform(-1.0, 1.0, size=(n_envs, act_dim)).astype(np.float32)
            expert = executed
            log_prob = np.full(n_envs, -act_dim * np.log(2.0), dtype=np.float32)  # uniform on [-1, 1]^A
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            obs = obs_as_tensor(self._last_obs, self.device).float().reshape(n_envs, -1)
            start = time.perf_counter()
            result = self.policy.plan(obs, deterministic=False)
            elapsed_ms = 1000.0 * (time.perf_counter() - start)
            expert_t = result.action
            exploration_noise = self._scheduled("exploration_noise", self.exploration_noise_schedule)
            noise_std = exploration_noise if exploration_noise > 0 else self.actor_std
            if exploration_noise > 0:
                if self._colored_noise is None:
                    noise = th.randn(expert_t.shape, generator=self.policy.generator, device=expert_t.device)
                else:
                    noise = self._colored_noise.sample(self.policy.generator, expert_t.device)
                executed_t = (expert_t + exploration_noise * noise).clamp(-1.0, 1.0)
            else:
                executed_t = expert_t
            log_prob = gaussian_log_prob(executed_t, expert_t, noise_std).cpu().numpy()
            expert = expert_t.cpu().numpy()
            executed = executed_t.cpu().numpy()
            self.logger.record_mean("planner/time_ms_per_step", elapsed_ms / n_envs)
            self.logger.record_mean("planner/expert_score", float(result.score.mean()))
            if self.greedy:  # the weighted mean never switches
                self.logger.record_mean("planner/greedy_switch_rate", float(result.greedy_switched.mean()))
            self.logger.record("rollout/exploration_noise", exploration_noise)
        self.replay_buffer.set_pending(expert, log_prob)
        return self.policy.unscale_action(executed), executed

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Refuse non-finite observations or rewards before they reach the buffer and the normalisers."""
        for i, info in enumerate(infos):
            candidates = (("observation", np.asarray(new_obs)[i]), ("reward", np.asarray(reward)[i]))
            if info.get("terminal_observation") is not None:
                candidates += (("terminal observation", info["terminal_observation"]),)
            for name, value in candidates:
                if not np.isfinite(np.asarray(value, dtype=np.float64)).all():
                    raise ValueError(
                        f"The env returned a non-finite {name} (NaN or inf) at env step {self.num_timesteps} "
                        f"(env index {i}): {value}. CriticPI2 cannot learn a model from it; fix the env or end the "
                        "episode before such states."
                    )
        if self._colored_noise is not None:
            for i in np.flatnonzero(dones):
                self._colored_noise.reset(int(i))
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _scheduled(self, name: str, schedule: Schedule, high: float = math.inf) -> float:
        """
        :param name: the argument the schedule came from, for the message
        :param schedule: a schedule of the remaining progress
        :param high: largest allowed value (the smallest is 0)
        :return: its value now; a last rollout of ``train_freq`` steps can run past ``total_timesteps``
            (progress < 0), where the schedule's end holds
        """
        value = float(schedule(max(0.0, self._current_progress_remaining)))
        if not 0.0 <= value <= high:
            raise ValueError(f"The {name} schedule gave {value!r}; it must be in [0, {high}]")
        return value

    # -------------------------------------------------------------- training

    def _terminations(self, positions: slice | np.ndarray) -> np.ndarray:
        """
        :param positions: buffer positions to read
        :return: whether each stored step terminated (done, not truncated), bool (P, n_envs)
        """
        buffer = self.replay_buffer
        return buffer.dones[positions] * (1.0 - buffer.timeouts[positions]) > 0

    def _stored_transitions(
        self, positions: slice | np.ndarray, max_rows: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        :param positions: buffer positions to read (every env's transition at each)
        :param max_rows: draw this many of the transitions at random when there are more
        :return: observations, actions, next observations, rewards and terminations (bool), one row per
            transition, observations and rewards normalised as the networks see them (``VecNormalize``)
        """
        buffer = self.replay_buffer
        obs = buffer.observations[positions]  # (P, n_envs, obs_dim)
        rows = obs.shape[0] * buffer.n_envs
        obs = obs.reshape(rows, -1)
        actions = buffer.actions[positions].reshape(rows, -1)
        next_obs = buffer.next_observations[positions].reshape(rows, -1)
        rewards = buffer.rewards[positions].reshape(-1)
        ends = self._terminations(positions).reshape(-1)
        if max_rows is not None and rows > max_rows:
            idx = np.random.randint(0, rows, size=max_rows)
            obs, actions, next_obs, rewards, ends = obs[idx], actions[idx], next_obs[idx], rewards[idx], ends[idx]
        if self._vec_normalize_env is not None:
            obs = self._vec_normalize_env.normalize_obs(obs)
            next_obs = self._vec_normalize_env.normalize_obs(next_obs)
            rewards = self._vec_normalize_env.normalize_reward(rewards)
        return obs, actions, next_obs, rewards, ends

    def _update_normalizers(self) -> None:
        """Set the input and target statistics of the networks from (up to 100k) stored transitions."""
        obs, _, next_obs, rewards, ends = self._stored_transitions(slice(None, self.replay_buffer.size()), 100_000)
        obs_t = th.as_tensor(obs, dtype=th.float32, device=self.device)
        next_t = th.as_tensor(next_obs, dtype=th.float32, device=self.device)
        self.policy.obs_normalizer.update(obs_t)
        self.policy.dynamics.delta_normalizer.update(next_t - obs_t)
        # States spread at least as much as one step moves them: a feature that is constant in the
        # observations but not in the next ones (InvertedDoublePendulum's constraint force, nonzero
        # only in some terminal observations) would otherwise get the floor std, and imagined
        # deviations in it would explode through the model.
        self.policy.obs_normalizer.std.copy_(
            th.maximum(self.policy.obs_normalizer.std, self.policy.dynamics.delta_normalizer.std)
        )
        # Optionally keep imagined states within the data's box (plus a margin) and values within
        # the discounted returns the rewards allow (see ``bound_values``).
        if self.state_bound_margin is not None:
            low = th.minimum(obs_t.min(dim=0).values, next_t.min(dim=0).values)
            high = th.maximum(obs_t.max(dim=0).values, next_t.max(dim=0).values)
            margin = self.state_bound_margin * (high - low)
            self.policy.dynamics.state_bounds.set(low - margin, high + margin)
        if self.bound_values:
            # V = sum_{t<T} gamma^t r_t + gamma^T r_T with at most one terminating step T.
            alive, end = rewards[~ends], rewards[ends]
            scale = 1.0 / (1.0 - self.gamma)
            low = min(0.0, float(alive.min(initial=0.0))) * scale + min(0.0, float(end.min(initial=0.0)))
            high = max(0.0, float(alive.max(initial=0.0))) * scale + max(0.0, float(end.max(initial=0.0)))
            self.policy.value_bounds.set(th.tensor(low), th.tensor(high))
        model = self.policy.reward_model
        if model is not None:
            rewards_t = th.as_tensor(rewards, dtype=th.float32, device=self.device)
            model.reward_normalizer.update(rewards_t.unsqueeze(-1))
            if not model.learns_terminations:
                # Every stored step, not the sample above: a rare termination must not be missed.
                if self._terminations(slice(None, self.replay_buffer.size())).any():
                    model.learn_terminations()

    def held_out_model_errors(self) -> dict[str, float]:
        """
        Errors of the learned models on the env steps stored since the last round of updates, which
        they have not been trained on. ``train`` logs them before each round:
        ``train/dynamics_heldout_rel_mse`` (the dynamics model's MSE on the normalised deltas of eq. 12,
        the held-out counterpart of ``train/dynamics_loss``: each state feature's delta is scaled by its
        std in the replay data, so 1 is no better than predicting the mean delta) and, with
        ``reward_model="learned"``, ``train/reward_heldout_rel_mse`` (MSE over the replay data's reward
        variance: 1 is no better than predicting the mean), ``train/termination_heldout_accuracy`` and,
        when those steps hold terminations, ``train/termination_heldout_recall`` (the share of them
        predicted).

        :return: those values by name; empty before the first round or when no step was stored since
        """
        buffer = self.replay_buffer
        start = getattr(self, "_held_out_start", None)
        if buffer is None or start is None:
            return {}
        n_new = (buffer.pos - start) % buffer.buffer_size
        if n_new == 0:
            return {}
        positions = (start + np.arange(n_new)) % buffer.buffer_size  # (n_new,) stored since the last round
        obs, actions, next_obs, rewards, ends = self._stored_transitions(positions)

        def tensor(x: np.ndarray) -> th.Tensor:
            return th.as_tensor(x, dtype=th.float32, device=self.device)

        obs_t, actions_t, next_t = tensor(obs), tensor(actions), tensor(next_obs)
        model = self.policy.reward_model
        with th.no_grad():
            errors = {"dynamics_heldout_rel_mse": self.policy.dynamics.loss(obs_t, actions_t, next_t).item()}
            if model is None:
                return errors
            predicted = model.reward(obs_t, actions_t, next_t).cpu().numpy()
            terminated = model.terminated(next_t).cpu().numpy()
        variance = max(float(model.reward_normalizer.std.item()) ** 2, 1e-8)
        errors["reward_heldout_rel_mse"] = float(np.mean((predicted - rewards) ** 2)) / variance
        errors["termination_heldout_accuracy"] = float(np.mean(terminated == ends))
        if ends.any():
            errors["termination_heldout_recall"] = float(np.mean(terminated[ends]))
        return errors

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """
        Update the dynamics model (eq. 12), the reward and termination heads, the actor (imitation of
        the planner's expert actions) and the critic (V-trace targets, eq. 15) on replay sequences.

        :param gradient_steps: number of updates
        :param batch_size: sequences per update
        """
        for key, value in self.held_out_model_errors().items():
            self.logger.record(f"train/{key}", value)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        self._update_normalizers()
        policy = self.policy
        logs: dict[str, list[float]] = {"dynamics_loss": [], "actor_loss": [], "critic_loss": [], "value": []}
        if policy.reward_model is not None:
            logs.update(reward_loss=[], termination_loss=[])

        window = self.recent_window
        if window is not None and self.recent_growth > 0:
            window = max(window, math.ceil(self.recent_growth * self.replay_buffer.size()))
        recent_fraction = self._scheduled("recent_fraction", self.recent_fraction_schedule, high=1.0)
        if window is not None:
            self.logger.record("train/recent_fraction", recent_fraction)
        # bf16_training: the update's matrix products, forward and backward, through oneDNN with
        # bfloat16 inputs allowed.
        with bf16_matmul(self.bf16_training_active):
            for step in range(gradient_steps):
                update = self._n_updates + step  # counted across rounds, for the delays
                # Imagined targets read the first step only; the draw is the same for any length.
                length = 1 if self.value_expansion > 0 else self.vtrace_steps
                seq = self.replay_buffer.sample_sequences(batch_size, length, self._vec_normalize_env, window, recent_fraction)
                obs = seq.observations.float()  # (B, n, obs_dim)
                next_obs = seq.next_observations.float()  # (B, n, obs_dim)
                obs0, act0, next0 = obs[:, 0], seq.actions[:, 0], next_obs[:, 0]  # (B, ...)
                batch, n = seq.mask.shape

                # Model: MSE on normalised deltas (eq. 12); learned reward and termination when needed. On
                # every d-th update (``model_delay``).
                losses: list[th.Tensor] = []
                if update % self.model_delay == 0:
                    dynamics_loss = policy.dynamics.loss(obs0, act0, next0)
                    losses.append(dynamics_loss)
                    logs["dynamics_loss"].append(dynamics_loss.item())
                    if policy.reward_model is not None:
                        reward_loss, termination_loss = policy.reward_model.loss(
                            obs0, act0, next0, seq.rewards[:, 0], seq.terminations[:, 0]
                        )
                        losses.append(reward_loss)
                        logs["reward_loss"].append(reward_loss.item())
                        if termination_loss is not None:
                            losses.append(termination_loss)
                            logs["termination_loss"].append(termination_loss.item())

                # Actor: imitation of the expert actions (Gaussian NLL with fixed sigma = scaled MSE).
                actor_action, first_step = None, None
                if self.train_actor:
                    actor_action = policy.actor(obs0)  # (B, A)
                    actor_loss = F.mse_loss(actor_action, seq.expert_actions[:, 0])
                    delay = self.value_gradient_delay
                    if self.actor_value_gradient > 0 and update % delay == 0:
                        # Also climb Q(s, pi(s)) = r + gamma (1 - done) V(s') through the model (the networks
                        # other than the actor held fixed), scaled as TD3+BC does: alpha / mean |Q|.
                        # On every k-th row (k = ceil(B / value_gradient_batch_size)), so that a recent window's
                        # share of the batch is kept; on every d-th update at d times the weight.
                        rows = self._value_gradient_rows(batch)
                        q, model_step = self._model_q(obs0[rows], actor_action[rows])  # (B / k,)
                        if rows.step == 1:
                            first_step = model_step  # every row: the imagined targets' first step too
                        weight = delay * self.actor_value_gradient
                        actor_loss = actor_loss - weight * q.mean() / q.abs().mean().detach().clamp_min(1e-6)
                        logs.setdefault("actor_q", []).append(q.mean().item())
                    losses.append(actor_loss)
                    logs["actor_loss"].append(actor_loss.item())

                # Critic: V-trace targets (eq. 15) over the sequence; target policy per ``vtrace_target``.
                # Planners that do not bootstrap (Monte Carlo scoring) have no use for it.
                if self.use_critic:
                    with th.no_grad():
                        if self.value_expansion > 0:
                            # The actor's action on the batch, and with the value gradient on every row its
                            # model step, are the rollout's first step: computed once.
                            first_action = None if actor_action is None else actor_action.detach()
                            targets = self.imagined_targets(obs0, first_action, first_step)  # (B,)
                        elif self.vtrace_target == "behaviour" and self.rho_bar >= 1.0 and self.c_bar >= 1.0:
                            # All ratios are 1: V-trace is the n-step return, so the target critic only
                            # evaluates each sequence's bootstrap state (B states instead of B * (n + 1)).
                            bootstrap = policy.critic_target.bounded(bootstrap_observations(next_obs, seq.mask))  # (B,)
                            targets = nstep_targets(bootstrap, seq.rewards, seq.terminations, seq.mask, self.gamma)
                        else:
                            values, next_values = sequence_values(policy.critic_target.bounded, obs, next_obs, seq.mask)
                            if self.vtrace_target == "actor":
                                flat_obs = obs.reshape(batch * n, -1)
                                log_pi = policy.actor.log_prob(flat_obs, seq.actions.reshape(batch * n, -1)).view(batch, n)
                                log_rhos = log_pi - seq.behaviour_log_probs
                            else:
                                log_rhos = th.zeros_like(seq.rewards)
                            targets = vtrace_targets(
                                values,
                                next_values,
                                seq.rewards,
                                seq.terminations,
                                log_rhos,
                                seq.mask,
                                self.gamma,
                                self.rho_bar,
                                self.c_bar,
                            )
                    predicted = policy.critic(obs0)
                    row_weights = None  # (B,) or None: every row weighs 1
                    if self.critic_old_weight < 1.0:
                        old = seq.ages > self.critic_old_age  # (B,)
                        row_weights = th.where(old, self.critic_old_weight, 1.0).to(predicted.dtype)
                    critic_loss = expectile_loss(predicted, targets, self.critic_expectile, row_weights)
                    losses.append(critic_loss)
                    logs["critic_loss"].append(critic_loss.item())
                    logs["value"].append(predicted.mean().item())

                if not losses:  # a delayed model with neither actor nor critic to train
                    continue
                loss = sum(losses[1:], losses[0])  # (), the left-to-right sum
                if not th.isfinite(loss):
                    raise RuntimeError(
                        f"CriticPI2: a training loss became non-finite at {self.num_timesteps} env steps "
                        f"({ {k: v[-1] for k, v in logs.items() if v} }). Check the env's observations and rewards "
                        "for NaN/inf, or lower the learning rate."
                    )
                policy.optimizer.zero_grad()
                loss.backward()
                policy.optimizer.step()
                if self.use_critic:
                    polyak_update(policy.critic.parameters(), policy.critic_target.parameters(), self.tau)

        self._n_updates += gradient_steps
        self._held_out_start = self.replay_buffer.pos  # what is stored from here on is held out of this round
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            if values:
                self.logger.record(f"train/{key}", float(np.mean(values)))

    def imagined_targets(
        self,
        obs: th.Tensor,
        first_action: th.Tensor | None = None,
        first_step: tuple[th.Tensor, th.Tensor, th.Tensor] | None = None,
    ) -> th.Tensor:
        """
        Critic targets by model-based value expansion (``value_expansion``): the actor's mean action
        runs ``k`` steps from ``obs`` through the dynamics model, and the target is the imagined return
        ``sum_{j<k} gamma^j r_j + gamma^k V'(s_k)`` (eq. 13 with the actor's actions), masked after a
        predicted termination, with the bounded target critic ``V'``.

        :param obs: (B, obs_dim)
        :param first_action: the actor's mean action at ``obs``, (B, A), where the caller has it (None:
            computed here)
        :param first_step: the model's next state, reward and termination for ``first_action``, (B, obs_dim),
            (B,), (B,), where the caller has them (None: computed here); needs ``first_action``
        :return: the targets, (B,)
        """
        policy = self.policy
        steps = self.value_expansion
        if first_action is None:
            if first_step is not None:
                raise ValueError("imagined_targets: first_step needs the first_action it came from")
            plan = obs.new_zeros(obs.shape[0], 1, 0, self.action_space.shape[0])  # (B, 1, 0, A): the actor acts throughout
        else:
            plan = first_action.view(obs.shape[0], 1, 1, -1)  # (B, 1, 1, A): the actor's first action, given
        with th.no_grad():
            returns = imagine_returns(
                obs,
                plan,
                policy.actor,
                policy.dynamics,
                policy.outcome,
                policy.critic_target.bounded,
                steps,
                self.gamma,
                first_step,
            )  # (B, 1)
        return returns[:, 0]

    def _value_gradient_rows(self, batch: int) -> slice:
        """:return: the rows of a batch of ``batch`` that the actor's value gradient runs on."""
        size = self.value_gradient_batch_size
        return slice(None, None, 1 if size is None or size >= batch else math.ceil(batch / size))

    def _model_q(self, obs: th.Tensor, action: th.Tensor) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor, th.Tensor]]:
        """
        ``Q(s, a) = r(s, a, s') + gamma (1 - done(s')) V(s')`` with ``s'`` from the dynamics model, its
        gradient reaching ``action`` only (the model, reward and critic weights are held fixed).

        :param obs: (B, obs_dim)
        :param action: normalised actions, (B, A)
        :return: Q, (B,), and the model step it took: ``s'``, ``r`` and ``done(s')``, (B, obs_dim), (B,),
            (B,), without gradient
        """
        policy = self.policy
        fixed = [m for m in (policy.dynamics, policy.reward_model, policy.critic) if m is not None]
        params = [p for m in fixed for p in m.parameters() if p.requires_grad]
        for p in params:
            p.requires_grad_(False)
        try:
            next_obs = policy.dynamics(obs, action)  # (B, obs_dim)
            reward, terminated = policy.outcome(obs, action, next_obs)  # (B,), (B,)
            value = policy.critic(next_obs) if self.use_critic else th.zeros_like(reward)  # (B,)
            q = reward + self.gamma * (~terminated).to(reward.dtype) * value
            return q, (next_obs.detach(), reward.detach(), terminated)
        finally:
            for p in params:
                p.requires_grad_(True)

    def learn(
        self: SelfCriticPI2,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfCriticPI2:
        """
        Train as every SB3 algorithm does.

        :param total_timesteps: env steps to collect
        :param callback: callback(s) called at every step
        :param log_interval: episodes between logs
        :param tb_log_name: name of the tensorboard run (default: the class name, e.g. ``CriticPI2``, ``PI2``)
        :param reset_num_timesteps: restart the step count (False: continue, e.g. after ``load``)
        :param progress_bar: show a progress bar
        :return: the trained model
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name or type(self).__name__,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """
        Save the model as SB3 does, atomically: the zip is written to a temporary file beside the
        target and moved over it, so a crash mid-save leaves the previous file intact.

        :param path: where to save (``.zip`` is appended when the name has no suffix), or a file object
        :param exclude: attributes to leave out, besides the default ones
        :param include: attributes to save although excluded by default
        """
        self.planner_generator_state = self.policy.generator.get_state()
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude, include)
            return
        target = pathlib.Path(path)
        if target.suffix == "":
            target = target.with_suffix(".zip")
        buffer = io.BytesIO()
        super().save(buffer, exclude, include)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        try:
            tmp.write_bytes(buffer.getvalue())
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfCriticPI2],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfCriticPI2:
        """
        Load a saved model as SB3 does, after checking the file: a damaged or truncated zip, or one
        saved by another algorithm, is a clear ``ValueError`` before anything is built.

        :param path: the saved model (``.zip`` may be left out), or a file object
        :param env: the environment to run it in; its spaces must equal the saved ones
        :param device: device of the networks
        :param custom_objects: objects replacing saved ones on load (see SB3)
        :param print_system_info: print the system info of the saved model
        :param force_reset: reset the env before the next ``learn`` (see SB3)
        :param kwargs: attributes changed on load
        :return: the model
        """
        if isinstance(path, io.BufferedIOBase):
            path = io.BytesIO(path.read())
        check_saved_model(path, cls.__name__, custom_objects)
        if isinstance(path, io.BytesIO):
            path.seek(0)
        model = super().load(
            path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        model.policy.set_generator_state(model.planner_generator_state)
        return model

    def _excluded_save_params(self) -> list[str]:
        # A position in this run's replay buffer: meaningless for the buffer a loaded model gets.
        return [*super()._excluded_save_params(), "_held_out_start", "_colored_noise", "bf16_training_active"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], ["planner_generator_state"]


def check_bf16_training(value: Any, device: th.device) -> None:
    """
    :param value: ``bf16_training``
    :param device: the device the networks train on
    :raise ValueError: where it is not a bool or "auto", or True where torch lacks oneDNN's flag or the
        device is not the CPU
    """
    if not isinstance(value, bool) and value != "auto":
        raise ValueError(f"bf16_training must be True, False or 'auto', got {value!r}")
    if value is True:
        check_bf16_supported("bf16_training=True")
        if device.type != "cpu":
            raise ValueError(
                f"bf16_training=True is a setting of oneDNN, a CPU library; the device is {device} "
                "(bf16_training=False trains there; CriticPI2.load takes it too)"
            )


def check_number(name: str, value: Any, high: float = math.inf, meaning: str = "") -> None:
    """
    :param name: the constructor argument, for the message
    :param value: its value
    :param high: largest allowed value (``math.inf``: any finite number)
    :param meaning: what its values mean, for the message
    :raises ValueError: unless ``value`` is a finite int or float in ``[0, high]``
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= high or math.isinf(value):
        allowed = "a number >= 0" if math.isinf(high) else f"a number in [0, {high:g}]"
        raise ValueError(f"{name} must be {allowed} ({meaning}), got {value!r}")


def is_count(value: Any) -> bool:
    """:return: whether ``value`` is an int >= 1 (not a bool)"""
    return not isinstance(value, bool) and isinstance(value, int) and value >= 1


def check_count(name: str, value: Any, meaning: str = "") -> None:
    """
    :param name: the constructor argument, for the message
    :param value: its value
    :param meaning: what its values mean, for the message
    :raises ValueError: unless ``value`` is an int >= 1 (not a bool)
    """
    if not is_count(value):
        raise ValueError(f"{name} must be a positive int ({meaning}), got {value!r}")


def check_optional_count(name: str, value: Any, meaning: str = "") -> None:
    """
    :param name: the constructor argument, for the message
    :param value: its value
    :param meaning: what its values mean, for the message
    :raises ValueError: unless ``value`` is None or an int >= 1 (not a bool)
    """
    if value is not None and not is_count(value):
        raise ValueError(f"{name} must be a positive int or None ({meaning}), got {value!r}")


def check_spaces(obs_space: spaces.Space, act_space: spaces.Space) -> None:
    """
    :param obs_space: the env's observation space
    :param act_space: the env's action space
    :raises ValueError: naming the space given and what is supported
    """
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(
            f"CriticPI2 supports flat (1-D) Box observation spaces only, got {obs_space}. "
            "Flatten Dict/Tuple observations and use a feature vector instead of images."
        )
    if not isinstance(act_space, spaces.Box) or len(act_space.shape) != 1:
        raise ValueError(f"CriticPI2 supports 1-D Box action spaces only, got {act_space}")
    if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
        raise ValueError(f"CriticPI2 needs a bounded action space (finite low and high), got {act_space}")


def check_saved_model(
    path: str | pathlib.Path | io.BytesIO, algo_name: str = "CriticPI2", custom_objects: dict[str, Any] | None = None
) -> None:
    """
    Check that a file holds an intact model saved by :class:`CriticPI2` (or one of its variants).

    :param path: the zip (``.zip`` may be left out) or an in-memory copy
    :param algo_name: the class loading it, for the messages
    :param custom_objects: objects that replace saved ones on load
    :raises ValueError: naming the file and what is wrong with it
    """
    name = "<file object>" if isinstance(path, io.BytesIO) else str(path)
    if not isinstance(path, io.BytesIO):
        candidate = pathlib.Path(path)
        if not candidate.exists() and candidate.suffix != ".zip" and candidate.with_suffix(".zip").exists():
            candidate = candidate.with_suffix(".zip")
        if not candidate.is_file():
            raise FileNotFoundError(f"No saved model at {name}")
        path, name = candidate, str(candidate)
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
            members = set(archive.namelist())
            text = archive.read("data").decode() if "data" in members else None
    except (zipfile.BadZipFile, EOFError, OSError) as e:
        raise ValueError(f"{name} is not a readable model zip (truncated or corrupted?): {e}") from e
    if damaged is not None:
        raise ValueError(f"{name} is corrupted: its member {damaged!r} fails the CRC check")
    if text is None or "policy.pth" not in members:
        raise ValueError(
            f"{name} is not a complete Stable-Baselines3 model zip "
            "(no 'data' or 'policy.pth' inside: truncated, or not a model)"
        )
    try:
        data = json_to_data(text, custom_objects=custom_objects)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{name}: the saved attributes cannot be read: {e}") from e
    policy_class = data.get("policy_class")
    if not (isinstance(policy_class, type) and issubclass(policy_class, CriticPI2Policy)) or "n_samples" not in data:
        saved = getattr(policy_class, "__name__", repr(policy_class))
        raise ValueError(
            f"{name} was saved by another algorithm (its policy is {saved}), not by {algo_name}; "
            "load it with that algorithm's class"
        )
