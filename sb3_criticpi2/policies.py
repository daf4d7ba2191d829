"""Networks of Critic PI2 and the policy that holds them and plans with them."""

import contextlib
import hashlib
import logging
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

from sb3_criticpi2.compiled_planner import COMPILED_MAX_BF16_SAMPLES, CompiledPlanner
from sb3_criticpi2.planner import PlannerConfig, PlanResult, draw_noise, plan
from sb3_criticpi2.planning_networks import (
    PlanningNetworks,
    amx_available,
    check_bf16_supported,
    flush_denormals,
    warn_without_onednn_path,
)
from sb3_criticpi2.rewards import KnownTask, OutcomeFn, RewardFn, TerminationFn

logger = logging.getLogger(__name__)


def mlp(in_dim: int, out_dim: int, net_arch: list[int], activation_fn: type[nn.Module]) -> nn.Sequential:
    """
    A plain MLP.

    :param in_dim: input size
    :param out_dim: output size
    :param net_arch: hidden layer sizes
    :param activation_fn: activation after every hidden layer
    :return: the network
    """
    layers: list[nn.Module] = []
    last = in_dim
    for size in net_arch:
        layers += [nn.Linear(last, size), activation_fn()]
        last = size
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class Normalizer(nn.Module):
    """
    Per-dimension mean and std of replay data, saved with the policy.

    :param dim: number of features
    :param min_std: floor of the std, so constant features do not blow up
    """

    def __init__(self, dim: int, min_std: float = 1e-4):
        super().__init__()
        self.min_std = min_std
        self.register_buffer("mean", th.zeros(dim))
        self.register_buffer("std", th.ones(dim))

    def update(self, data: th.Tensor) -> None:
        """
        Set the statistics from a batch of data.

        :param data: (N, dim)
        """
        self.mean.copy_(data.mean(dim=0))
        self.std.copy_(data.std(dim=0, unbiased=False).clamp_min(self.min_std) if data.shape[0] > 1 else self.std)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: (..., dim) in data units
        :return: (..., dim) z-scores
        """
        return (x - self.mean) / self.std

    def inverse(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: (..., dim) z-scores
        :return: (..., dim) in data units
        """
        return x * self.std + self.mean


class Bounds(nn.Module):
    """
    Box a quantity into the range seen in replay data (infinite until set), saved with the policy.

    Imagined trajectories must not leave the data: a model or critic queried far outside it
    extrapolates, and the planner's max over candidates would pick exactly those errors.

    :param dim: number of features
    """

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("low", th.full((dim,), -th.inf))
        self.register_buffer("high", th.full((dim,), th.inf))

    def set(self, low: th.Tensor, high: th.Tensor) -> None:
        """
        :param low: lower bounds, (dim,) or a scalar
        :param high: upper bounds, (dim,) or a scalar
        """
        self.low.copy_(th.as_tensor(low, dtype=self.low.dtype).expand_as(self.low))
        self.high.copy_(th.as_tensor(high, dtype=self.high.dtype).expand_as(self.high))

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: (..., dim)
        :return: ``x`` clipped to ``[low, high]``
        """
        return th.clamp(x, self.low, self.high)


class DynamicsModel(nn.Module):
    """
    Delta dynamics ``s' = s + f_theta(s, a)`` (paper eq. 12), with normalised inputs and targets.

    :param obs_dim: observation size
    :param act_dim: action size (actions are normalised to [-1, 1])
    :param obs_normalizer: normaliser of observations, shared with the other networks
    :param net_arch: hidden layer sizes
    :param activation_fn: activation
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        obs_normalizer: Normalizer,
        net_arch: list[int],
        activation_fn: type[nn.Module],
    ):
        super().__init__()
        self.obs_normalizer = obs_normalizer
        self.delta_normalizer = Normalizer(obs_dim, min_std=1e-6)
        self.state_bounds = Bounds(obs_dim)
        self.net = mlp(obs_dim + act_dim, obs_dim, net_arch, activation_fn)

    def normalised_delta(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """:return: the predicted normalised delta, (N, obs_dim)."""
        return self.net(th.cat([self.obs_normalizer(obs), action], dim=-1))

    def forward(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """:return: the predicted next observation, kept inside the replay data's box, (N, obs_dim)."""
        return self.state_bounds(obs + self.delta_normalizer.inverse(self.normalised_delta(obs, action)))

    def loss(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """:return: MSE between predicted and true normalised deltas."""
        target = self.delta_normalizer(next_obs - obs)
        return F.mse_loss(self.normalised_delta(obs, action), target)


class RewardModel(nn.Module):
    """
    Learned reward ``r(s, a, s')`` and termination classifier ``done(s')`` for envs without known functions.

    The termination classifier starts switched off: it predicts no termination and is not trained
    until the collected data holds one (:meth:`learn_terminations`). Envs that never terminate
    (HalfCheetah, Reacher, Pendulum) so skip a network in every update and every imagined step,
    where a classifier trained on all-negative labels would predict the same. The switch is saved
    with the weights.

    :param obs_dim: observation size
    :param act_dim: action size
    :param obs_normalizer: shared observation normaliser
    :param net_arch: hidden layer sizes
    :param activation_fn: activation
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        obs_normalizer: Normalizer,
        net_arch: list[int],
        activation_fn: type[nn.Module],
    ):
        super().__init__()
        self.obs_normalizer = obs_normalizer
        self.reward_normalizer = Normalizer(1)
        self.reward_net = mlp(2 * obs_dim + act_dim, 1, net_arch, activation_fn)
        self.termination_net = mlp(obs_dim, 1, net_arch, activation_fn)
        # Saved with the weights; read in the planner's loop through the Python mirror (no sync).
        self.register_buffer("terminations_learned", th.tensor(False))
        self._terminations_learned = False

    @property
    def learns_terminations(self) -> bool:
        """Whether the termination classifier is on (trained and predicting); off until data holds a termination."""
        return self._terminations_learned

    def learn_terminations(self) -> None:
        """Switch the termination classifier on, for good: the data holds a termination."""
        self.terminations_learned.fill_(True)
        self._terminations_learned = True

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any, **kwargs: Any) -> None:
        key = prefix + "terminations_learned"
        if key not in state_dict:
            # Saved before the switch existed: the classifier was always trained and used.
            state_dict[key] = th.tensor(True)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._terminations_learned = bool(self.terminations_learned)

    def _reward_features(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        return th.cat([self.obs_normalizer(obs), action, self.obs_normalizer(next_obs)], dim=-1)

    def reward(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """:return: predicted rewards, (N,)."""
        out = self.reward_net(self._reward_features(obs, action, next_obs))
        return self.reward_normalizer.inverse(out).squeeze(-1)

    def terminated(self, next_obs: th.Tensor) -> th.Tensor:
        """:return: predicted terminations, bool (N,); all False while the classifier is off."""
        if not self._terminations_learned:
            return th.zeros(next_obs.shape[:-1], dtype=th.bool, device=next_obs.device)
        return self.termination_net(self.obs_normalizer(next_obs)).squeeze(-1) > 0.0

    def loss(
        self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor, reward: th.Tensor, termination: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """
        :return: MSE on normalised rewards and binary cross-entropy on terminations (None while the
            termination classifier is off)
        """
        pred = self.reward_net(self._reward_features(obs, action, next_obs)).squeeze(-1)
        reward_loss = F.mse_loss(pred, self.reward_normalizer(reward.unsqueeze(-1)).squeeze(-1))
        if not self._terminations_learned:
            return reward_loss, None
        logits = self.termination_net(self.obs_normalizer(next_obs)).squeeze(-1)
        termination_loss = F.binary_cross_entropy_with_logits(logits, termination)
        return reward_loss, termination_loss


class Actor(nn.Module):
    """
    Fixed-variance Gaussian actor ``pi(a|s) = N(mu_phi(s), sigma^2 I)`` with a tanh mean in [-1, 1].

    :param obs_dim: observation size
    :param act_dim: action size
    :param obs_normalizer: shared observation normaliser
    :param net_arch: hidden layer sizes
    :param activation_fn: activation
    :param std: the fixed sigma
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        obs_normalizer: Normalizer,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        std: float,
    ):
        super().__init__()
        self.obs_normalizer = obs_normalizer
        self.std = std
        self.net = mlp(obs_dim, act_dim, net_arch, activation_fn)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """:return: the mean action, (N, act_dim)."""
        return th.tanh(self.net(self.obs_normalizer(obs)))

    def log_prob(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """:return: ``log pi(a|s)`` under the fixed-sigma Gaussian, summed over action dims, (N,)."""
        return gaussian_log_prob(action, self(obs), self.std)


class ValueCritic(nn.Module):
    """
    State-value critic ``V_psi(s)``.

    :param obs_dim: observation size
    :param obs_normalizer: shared observation normaliser
    :param value_bounds: shared range ``[min r, max r] / (1 - gamma)`` of possible values
    :param net_arch: hidden layer sizes
    :param activation_fn: activation
    """

    def __init__(
        self,
        obs_dim: int,
        obs_normalizer: Normalizer,
        value_bounds: Bounds,
        net_arch: list[int],
        activation_fn: type[nn.Module],
    ):
        super().__init__()
        self.obs_normalizer = obs_normalizer
        self.value_bounds = value_bounds
        self.net = mlp(obs_dim, 1, net_arch, activation_fn)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """:return: ``V(s)``, (N,)."""
        return self.net(self.obs_normalizer(obs)).squeeze(-1)

    def bounded(self, obs: th.Tensor) -> th.Tensor:
        """:return: ``V(s)`` clipped to the discounted returns the replay rewards allow, (N,)."""
        return self.value_bounds(self(obs))


def gaussian_log_prob(action: th.Tensor, mean: th.Tensor, std: float) -> th.Tensor:
    """
    Log-density of a diagonal Gaussian with one std for every dimension.

    :param action: (..., act_dim)
    :param mean: (..., act_dim)
    :param std: the std
    :return: (...,)
    """
    var = std**2
    return (-((action - mean) ** 2) / (2 * var) - 0.5 * np.log(2 * np.pi * var)).sum(dim=-1)


NETWORKS = ("dynamics", "actor", "critic", "reward")
DEFAULT_NET_ARCH = [256, 256]


def resolve_net_arch(net_arch: list[int] | dict[str, list[int]] | None) -> dict[str, list[int]]:
    """
    Hidden layers of each network from ``net_arch``: one list for all, or a dict by network name
    (``dynamics``, ``actor``, ``critic``, ``reward``; missing ones get ``[256, 256]``).

    :param net_arch: the policy's argument
    :return: hidden layer sizes of every network
    """
    if net_arch is None or isinstance(net_arch, dict):
        given = dict(net_arch or {})
        unknown = sorted(set(given) - set(NETWORKS))
        if unknown:
            raise ValueError(f"net_arch has unknown networks {unknown}; choose from {list(NETWORKS)}")
        archs = {name: list(given.get(name, DEFAULT_NET_ARCH)) for name in NETWORKS}
    else:
        archs = {name: list(net_arch) for name in NETWORKS}
    for name, arch in archs.items():
        if len(arch) == 0 or not all(isinstance(size, int) and size > 0 for size in arch):
            raise ValueError(f"net_arch of the {name} needs at least one hidden layer of positive int sizes, got {arch}")
    return archs


class CriticPI2Policy(BasePolicy):
    """
    Policy of Critic PI2: dynamics model, actor, V critic (with target), optional learned reward and
    termination, and the PI2 planner that runs in ``predict``.

    :param observation_space: Observation space (flat Box)
    :param action_space: Action space (bounded Box)
    :param lr_schedule: Learning rate schedule
    :param net_arch: hidden layers of every network, or a dict of them by network (``dynamics``,
        ``actor``, ``critic``, ``reward``; see :func:`resolve_net_arch`)
    :param activation_fn: activation function
    :param actor_std: the actor's fixed sigma, in the normalised action box
    :param planner: planner settings (set by the algorithm)
    :param gamma: discount used to score imagined trajectories
    :param reward_fn: known ``r(s, a, s')`` in env units, or None to learn the reward
    :param termination_fn: known ``done(s')``, or None to learn it
    :param outcome_fn: optional fused ``(s, a, s') -> (r, done)`` equal to the two known functions
    :param plan_in_predict: plan in ``predict``; False gives the actor-only fast path
    :param bf16_planning: round the inputs of the planning networks' hidden-to-hidden GEMMs to
        bfloat16 (float32 accumulation and results) in batches of at least 128 samples, i.e. when 4 or
        more envs are planned in one call; smaller batches (one env), the first and output layers and
        training stay float32. None: where the networks are on a CPU with AMX tiles (a 256-wide layer
        on 256 samples runs 2.8x faster), else False. True needs torch >= 2.9 and the CPU
    :param compile_planner: plan through ``torch.compile`` (:mod:`sb3_criticpi2.compiled_planner`):
        one env's plan in 0.6x the time on a CPU, after seconds of compilation at the first plan of
        each batch size; batches of more than 128 first-iteration candidates (4 envs at K = 32) that
        take bfloat16 inputs (``bf16_planning``) stay eager, where they are faster. Where compilation
        fails, the eager planner serves (logged once)
    :param planner_seed: seed of the planner's generators (see :meth:`seed`)
    :param optimizer_class: optimizer
    :param optimizer_kwargs: optimizer arguments besides the learning rate
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.SiLU,
        actor_std: float = 0.1,
        planner: PlannerConfig | None = None,
        gamma: float = 0.99,
        reward_fn: RewardFn | None = None,
        termination_fn: TerminationFn | None = None,
        outcome_fn: OutcomeFn | None = None,
        plan_in_predict: bool = True,
        bf16_planning: bool | None = None,
        compile_planner: bool = False,
        planner_seed: int = 0,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
            normalize_images=False,
        )
        if (reward_fn is None) != (termination_fn is None):
            raise ValueError("Give both reward_fn and termination_fn, or neither (to learn both)")
        self.net_arch = resolve_net_arch(net_arch)
        self.activation_fn = activation_fn
        self.actor_std = actor_std
        self.planner_config = planner or PlannerConfig()
        self.gamma = gamma
        self.reward_fn = reward_fn
        self.termination_fn = termination_fn
        self.outcome_fn = outcome_fn
        self.plan_in_predict = plan_in_predict
        self.bf16_planning = bf16_planning  # checked by the setter
        if not isinstance(compile_planner, (bool, np.bool_)):
            raise ValueError(f"compile_planner must be True or False, got {compile_planner!r}")
        self.compile_planner = bool(compile_planner)
        self._compiled_planner: CompiledPlanner | None = None
        # On the networks' device (torch.randn refuses a generator of another device): see :attr:`generator`.
        self._generator = th.Generator()
        self._eval_generator = th.Generator()
        self.planner_seed = planner_seed
        self.seed(planner_seed)
        self._planning_tensors: list[th.Tensor] | None = None
        self._optimizer_steps = 0
        self._planning_cache: tuple[tuple, PlanningNetworks] | None = None
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        arch, act = self.net_arch, self.activation_fn
        self.obs_normalizer = Normalizer(obs_dim)
        self.dynamics = DynamicsModel(obs_dim, act_dim, self.obs_normalizer, arch["dynamics"], act)
        self.actor = Actor(obs_dim, act_dim, self.obs_normalizer, arch["actor"], act, std=self.actor_std)
        self.value_bounds = Bounds(1)
        self.critic = ValueCritic(obs_dim, self.obs_normalizer, self.value_bounds, arch["critic"], act)
        self.critic_target = ValueCritic(obs_dim, self.obs_normalizer, self.value_bounds, arch["critic"], act)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.reward_model = (
            RewardModel(obs_dim, act_dim, self.obs_normalizer, arch["reward"], act) if self.reward_fn is None else None
        )
        self.known_task = (
            None
            if self.reward_fn is None or self.termination_fn is None
            else KnownTask(self.reward_fn, self.termination_fn, obs_dim, self.outcome_fn)
        )
        low = th.as_tensor(self.action_space.low, dtype=th.float32)
        high = th.as_tensor(self.action_space.high, dtype=th.float32)
        # a_env = low + (a + 1) (high - low) / 2 = centre + a * half_range
        self.register_buffer("action_centre", (low + high) / 2, persistent=False)
        self.register_buffer("action_half_range", (high - low) / 2, persistent=False)
        # One optimizer over every trainable module: their losses touch disjoint parameters.
        params = [p for name, p in self.named_parameters() if not name.startswith("critic_target.")]
        kwargs = dict(self.optimizer_kwargs)
        if self.optimizer_class in (th.optim.Adam, th.optim.AdamW) and not {"fused", "foreach"} & set(kwargs):
            # The fused kernel updates every parameter in one call: half the time of the default on a CPU.
            kwargs["fused"] = True
        self.optimizer = self.optimizer_class(params, lr=lr_schedule(1), **kwargs)
        # Fused kernels update the weights without bumping their version counters: count the steps.
        self.optimizer.register_step_post_hook(self._count_optimizer_step)

    @property
    def bf16_planning(self) -> bool | None:
        """bfloat16 inputs for the planner's wide GEMMs (see the constructor); assigning takes effect at the next plan."""
        return self._bf16_planning

    @bf16_planning.setter
    def bf16_planning(self, value: bool | None) -> None:
        if not (value is None or isinstance(value, (bool, np.bool_))):
            raise ValueError(f"bf16_planning must be True, False or None (where the CPU has AMX), got {value!r}")
        if value:
            check_bf16_supported("bf16_planning=True")  # before any planning
            warn_without_onednn_path("bf16_planning=True", keeps="planning")
        self._bf16_planning = None if value is None else bool(value)

    def _count_optimizer_step(self, optimizer: th.optim.Optimizer, args: Any, kwargs: Any) -> None:
        self._optimizer_steps += 1

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("normalize_images", None)
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                actor_std=self.actor_std,
                planner=self.planner_config,
                gamma=self.gamma,
                reward_fn=self.reward_fn,
                termination_fn=self.termination_fn,
                outcome_fn=self.outcome_fn,
                plan_in_predict=self.plan_in_predict,
                bf16_planning=self.bf16_planning,
                compile_planner=self.compile_planner,
                planner_seed=self.planner_seed,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                lr_schedule=self._dummy_schedule,
            )
        )
        return data

    def seed(self, seed: int | None) -> None:
        """
        Seed the planner's generators: the running one (exploration, ``deterministic=False``) and the
        fixed one that ``deterministic=True`` restarts at every call.

        :param seed: the seed (None leaves the generators as they are)
        """
        if seed is None:
            return
        self.generator.manual_seed(seed)
        self.planner_seed = seed

    @property
    def generator(self) -> th.Generator:
        """
        The planner's running generator (planning noise and exploration noise), on the networks' device.

        After the policy moved to another device, the generator there is seeded from one draw of the
        old one, so a seeded run stays reproducible on every device (the streams of a CPU and a CUDA
        generator differ, so a move changes which noise follows).
        """
        device = self.device
        if self._generator.device != device:
            seed = int(th.randint(2**62, (1,), generator=self._generator).item())
            self._generator = th.Generator(device=device).manual_seed(seed)
        return self._generator

    def set_generator_state(self, state: th.Tensor) -> None:
        """
        Restore the running generator from :meth:`th.Generator.get_state`, saved on any device.

        A state of a kind of generator this machine cannot make (a CUDA one without CUDA) seeds the
        generator instead, with a logged warning.

        :param state: the saved state (a CPU byte tensor)
        """
        generator = self.generator
        try:
            generator.set_state(state)
            return
        except RuntimeError:
            pass
        # Saved on another kind of device (a CPU state has 5,056 bytes, a CUDA one 16): restore it
        # there, then move it as :attr:`generator` does.
        for device in ("cpu", "cuda"):
            if device == generator.device.type or (device == "cuda" and not th.cuda.is_available()):
                continue
            other = th.Generator(device=device)
            try:
                other.set_state(state)
            except RuntimeError:
                continue
            self._generator = other
            _ = self.generator
            return
        # A CUDA generator's state on a machine without CUDA: the stream cannot continue here. The
        # generator is seeded from the state instead (the same state always gives the same stream).
        seed = int.from_bytes(hashlib.sha256(state.cpu().numpy().tobytes()).digest()[:8], "little") >> 1
        generator.manual_seed(seed)
        logger.warning(
            "The saved planner generator state (%d bytes) fits no generator this machine can make (a CUDA "
            "generator without CUDA?): the running planner noise is seeded from it instead, so continued "
            "training draws other noise than on the saving machine (deterministic predictions are unchanged)",
            state.numel(),
        )

    def _eval_generator_for(self, device: th.device) -> th.Generator:
        """:return: the generator ``deterministic=True`` restarts from the seed, on ``device``."""
        if self._eval_generator.device != device:
            self._eval_generator = th.Generator(device=device)
        return self._eval_generator

    def unscale_action_tensor(self, action: th.Tensor) -> th.Tensor:
        """:return: the action mapped from [-1, 1] to the env's bounds."""
        return th.addcmul(self.action_centre, action, self.action_half_range)

    def outcome(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        Reward and termination of a batch of (imagined) transitions, known or learned.

        :param obs: (N, obs_dim)
        :param action: normalised actions, (N, act_dim)
        :param next_obs: (N, obs_dim)
        :return: rewards (N,) and terminations (N,) bool
        """
        if self.reward_model is not None:
            return self.reward_model.reward(obs, action, next_obs), self.reward_model.terminated(next_obs)
        assert self.known_task is not None
        reward, terminated = self.known_task.outcome(obs, self.unscale_action_tensor(action), next_obs)
        # Conversions only where needed: even a no-op ``.to`` costs a dispatch in the planner's loop.
        return reward if reward.dtype == obs.dtype else reward.to(obs.dtype), (
            terminated if terminated.dtype == th.bool else terminated.bool()
        )

    def planning_networks(self) -> PlanningNetworks:
        """
        The folded inference copies of dynamics, actor and critic, rebuilt only when a weight or a
        normaliser statistic changed since the last call: a step of the policy's optimiser (counted by
        a hook), or any other in-place change of a tensor (``load_state_dict``, normaliser updates),
        which bumps its version counter.

        :return: networks matching the current weights
        """
        if self._planning_tensors is None:
            modules = (self.dynamics, self.actor, self.critic)
            self._planning_tensors = [t for m in modules for t in (*m.parameters(), *m.buffers())]
        # The setting too: assigning ``policy.bf16_planning`` takes effect at the next call.
        versions = (self.bf16_planning, self._optimizer_steps, *((t.data_ptr(), t._version) for t in self._planning_tensors))
        if self._planning_cache is None or self._planning_cache[0] != versions:
            self.check_device()
            bf16 = self._bf16_resolved()
            self._planning_cache = (versions, PlanningNetworks(self.dynamics, self.actor, self.critic, bf16=bf16))
        return self._planning_cache[1]

    def _bf16_resolved(self) -> bool:
        """:return: whether the planning networks take bfloat16 inputs (``bf16_planning``, None resolved)."""
        if self.bf16_planning is None:
            return self.device.type == "cpu" and amx_available()
        return self.bf16_planning

    def check_device(self) -> None:
        """:raises ValueError: where a setting does not work on the networks' device."""
        if self.bf16_planning and self.device.type != "cpu":
            raise ValueError(
                f"bf16_planning=True rounds oneDNN's CPU GEMM inputs; the networks are on {self.device}: "
                "use bf16_planning=None or False there"
            )

    def plan(self, obs: th.Tensor, deterministic: bool = False) -> PlanResult:
        """
        Run the PI2 planner on a batch of observations.

        :param obs: (n_envs, obs_dim), float32
        :param deterministic: restart the planner's noise from a fixed seed, so the result depends on
            the observation and the weights only
        :return: expert actions in [-1, 1] and planner statistics
        """
        if deterministic:
            generator = self._eval_generator_for(obs.device).manual_seed(self.planner_seed)
        else:
            generator = self.generator
        flush = flush_denormals() if obs.device.type == "cpu" else contextlib.nullcontext()
        obs = obs.float()
        config = self.planner_config
        noise = None
        with th.inference_mode(), flush:
            # Wide batches whose hidden GEMMs take bfloat16 inputs plan eagerly (see COMPILED_MAX_BF16_SAMPLES).
            wide = obs.shape[0] * config.n_samples > COMPILED_MAX_BF16_SAMPLES
            if self.compile_planner and not (wide and self._bf16_resolved()):
                if self._compiled_planner is None or self._compiled_planner.device != obs.device:
                    self._compiled_planner = CompiledPlanner(obs.device)
                noise = draw_noise(config, obs.shape[0], self.action_centre.shape[0], generator, obs.dtype, obs.device)
                result = self._compiled_planner(self, obs, noise)
                if result is not None:
                    return result
            nets = self.planning_networks()
            return plan(obs, nets.actor, nets.dynamics, self.outcome, nets.value, config, self.gamma, generator, noise=noise)

    def set_training_mode(self, mode: bool) -> None:
        """
        Put the policy in training or evaluation mode; a no-op when it is in that mode already.

        SB3 calls this in every ``predict``; walking the ~40 submodules cost more than planning's
        bookkeeping. None of the networks has a mode-dependent layer (no dropout, no batch norm).

        :param mode: True for training mode
        """
        if mode != self.training:
            super().set_training_mode(mode)

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """
        :param obs: (n_envs, obs_dim) observations
        :param deterministic: restart the planner's noise from the seed (see :meth:`plan`)
        :return: (n_envs, action_dim) actions in [-1, 1], planned (or the actor's, with ``plan_in_predict=False``)
        """
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        assert isinstance(observation, th.Tensor)
        obs = observation.float().reshape(observation.shape[0], -1)
        if not self.plan_in_predict:
            with th.inference_mode():
                return self.planning_networks().actor(obs)
        return self.plan(obs, deterministic).action
