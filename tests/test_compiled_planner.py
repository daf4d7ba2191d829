"""The compiled planner (``compile_planner=True``): the eager planner's actions, no rebuild per weight update, the fallback."""

import copy
import functools
import logging
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from fast_settings import FAST
from torch._dynamo.utils import counters

from sb3_criticpi2 import MPC, PI2, CriticPI2
from sb3_criticpi2.compiled_planner import CompiledPlanner
from sb3_criticpi2.planner import draw_noise, plan


@functools.cache
def compile_failure() -> str | None:
    """:return: why inductor cannot compile here (with the compiled planner's options), or None."""
    if not any(shutil.which(cxx) for cxx in ("g++", "clang++", "c++")):
        return "no C++ compiler"
    try:
        th.compile(lambda x: th.nn.functional.silu(x @ x).sum(), options={"cpp_wrapper": True})(th.ones(4, 4))
    except Exception as error:  # the environment cannot build inductor's C++ (headers, toolchain)
        return f"{type(error).__name__}: {error}"
    return None


needs_compiler = pytest.mark.skipif("compile_failure() is not None", reason="inductor cannot compile C++ here")
IDP = "InvertedDoublePendulum-v5"


def observations(n_envs: int) -> th.Tensor:
    env = gym.make(IDP)
    obs = [env.reset(seed=i)[0] for i in range(n_envs)]
    return th.as_tensor(np.stack(obs), dtype=th.float32)


def twins(algo, **kwargs):
    """:return: an eager and a compiled model with the same weights (float32 planning, where the compiled path applies)."""
    kwargs["policy_kwargs"] = dict(bf16_planning=False, **kwargs.pop("policy_kwargs", {}))
    eager = algo("MlpPolicy", IDP, seed=0, **kwargs)
    kwargs["policy_kwargs"] = dict(kwargs["policy_kwargs"], compile_planner=True)
    compiled = algo("MlpPolicy", IDP, seed=0, **kwargs)
    compiled.policy.load_state_dict(eager.policy.state_dict())
    # Normaliser statistics away from the identity, as after the first update.
    for model in (eager, compiled):
        model.policy.obs_normalizer.mean.fill_(0.1)
        model.policy.obs_normalizer.std.fill_(2.0)
    return eager, compiled


@needs_compiler
@pytest.mark.parametrize(
    "algo, kwargs, n_envs",
    [
        (CriticPI2, {}, 1),
        (CriticPI2, {}, 4),
        (CriticPI2, {}, 16),
        (CriticPI2, dict(greedy=True), 4),  # the paper's keep-best
        # The baselines' planner settings (open loop, Monte Carlo; uniform random shooting) at a short horizon.
        (PI2, dict(horizon=5), 4),
        (MPC, dict(horizon=5, n_samples=64), 4),
    ],
)
def test_compiled_planner_plans_the_eager_planners_actions(algo, kwargs, n_envs):
    eager, compiled = twins(algo, **kwargs)
    obs = observations(n_envs)
    for deterministic in (True, False):
        expected = eager.policy.plan(obs, deterministic)
        got = compiled.policy.plan(obs, deterministic)
        assert compiled.policy._compiled_planner.failure is None
        assert th.allclose(got.score, expected.score, rtol=1e-5, atol=1e-4)
        if eager.policy.planner_config.greedy:  # a picked candidate: the same one
            assert th.allclose(got.action, expected.action, atol=1e-5), (got.action - expected.action).abs().max()
    if not eager.policy.planner_config.greedy:
        # PI2's weighted mean amplifies float32 rounding of the scores (softmax of min-max normalised costs
        # over lambda = 0.1): both float32 planners stand beside the eager planner in float64.
        reference = copy.deepcopy(eager.policy).double()
        config = reference.planner_config
        noise = draw_noise(
            config, n_envs, 1, th.Generator().manual_seed(reference.planner_seed), obs.dtype, obs.device
        ).double()
        with th.inference_mode():
            nets = reference.planning_networks()
            exact = plan(
                obs.double(),
                nets.actor,
                nets.dynamics,
                reference.outcome,
                nets.value,
                config,
                reference.gamma,
                None,
                noise=noise,
            )
        eager_error = (eager.policy.plan(obs, True).action.double() - exact.action).abs().max().item()
        compiled_error = (compiled.policy.plan(obs, True).action.double() - exact.action).abs().max().item()
        assert compiled_error <= max(1e-5, 3 * eager_error), (compiled_error, eager_error)
    # Both drew the same noise from their generators: the next exploration draw is the same too.
    assert th.equal(th.randn(3, generator=eager.policy.generator), th.randn(3, generator=compiled.policy.generator))


@needs_compiler
def test_learning_updates_reach_the_compiled_plan_without_recompiling():
    model = CriticPI2("MlpPolicy", "InvertedPendulum-v5", seed=0, **{**FAST, "policy_kwargs": dict(compile_planner=True)})
    model.learn(100)  # compiles the one-env plan at the first planned step
    graphs = counters["stats"]["unique_graphs"]
    obs = th.as_tensor(gym.make("InvertedPendulum-v5").reset(seed=0)[0], dtype=th.float32)[None]  # (1, 4)
    before = model.policy.plan(obs, deterministic=True).action
    model.learn(200, reset_num_timesteps=False)  # 150 more planned steps and three updates of every network
    planner = model.policy._compiled_planner
    assert planner.failure is None and set(planner.first_call_seconds) == {1}
    assert counters["stats"]["unique_graphs"] == graphs
    # The new weights plan: the compiled action moved and equals the eager planner's on the same weights.
    after = model.policy.plan(obs, deterministic=True).action
    assert not th.equal(after, before)
    model.policy.compile_planner = False
    assert th.allclose(model.policy.plan(obs, deterministic=True).action, after, atol=1e-5)


def test_a_failed_compilation_is_logged_once_and_the_eager_planner_serves(monkeypatch, caplog):
    def refuse(*args, **kwargs):
        raise RuntimeError("no C++ compiler found")

    eager, compiled = twins(CriticPI2)
    obs = observations(2)
    with caplog.at_level(logging.WARNING, logger="sb3_criticpi2.compiled_planner"):
        compiled.policy._compiled_planner = CompiledPlanner(th.device("cpu"))
        monkeypatch.setattr(compiled.policy._compiled_planner, "_compiled", refuse)
        for _ in range(3):
            expected, got = eager.policy.plan(obs), compiled.policy.plan(obs)
            assert th.equal(got.action, expected.action)
    warnings = [r for r in caplog.records if "planning eagerly" in r.getMessage()]
    assert len(warnings) == 1 and "no C++ compiler found" in warnings[0].getMessage()
    assert compiled.policy._compiled_planner.failure == "RuntimeError: no C++ compiler found"


def test_compile_planner_must_be_a_bool():
    with pytest.raises(ValueError, match="compile_planner must be True or False"):
        CriticPI2("MlpPolicy", "InvertedPendulum-v5", policy_kwargs=dict(compile_planner="yes"))
