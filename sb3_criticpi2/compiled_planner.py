"""
The planner compiled with ``torch.compile`` (inductor), for ``CriticPI2Policy(compile_planner=True)``.

One env's plan is about 300 small tensor ops (three iterations of model rollouts, rewards, values
and the path-integral update) whose Python dispatch costs more than their arithmetic on a CPU.
Compiled, the whole plan of a batch size is one graph: the GEMMs still run in oneDNN/MKL, while
the element-wise ops between them are fused into generated C++ loops, and ``cpp_wrapper`` calls the
kernels from C++ instead of Python.

The graph reads the policy's own modules (dynamics, actor, critic and the learned or known
reward), whose parameters and normaliser buffers are inputs of the graph: weight updates during
``learn`` reach it with no rebuild. A new batch size or planner setting compiles a new graph
(seconds; inductor caches the generated code on disk, so a later process starts faster). Where
compilation fails (no C++ compiler, an op inductor cannot lower, a user's reward function dynamo
cannot trace), the failure is logged once and the eager planner of :mod:`sb3_criticpi2.planner`
serves from then on. The noise is drawn outside the graph, from the same generator and in the same
shape as the eager planner draws it, so both plan the same actions (within float rounding).
"""

import logging
import time
from typing import TYPE_CHECKING

import torch as th

from sb3_criticpi2.planner import PlanResult, plan

if TYPE_CHECKING:
    from sb3_criticpi2.policies import CriticPI2Policy

logger = logging.getLogger(__name__)

# Where the eager planner would round GEMM inputs to bfloat16 (``bf16_planning``), batches of more than
# this many first-iteration candidates plan eagerly: on InvertedDoublePendulum-v5 (one core, AMX,
# 2026-12-16) 4 envs (128 candidates) planned in 0.627 ms per env compiled (float32) against 0.749 eager
# (bfloat16), 16 envs (512) in 0.486 against 0.386.
COMPILED_MAX_BF16_SAMPLES = 128


def _plan_with_modules(policy: "CriticPI2Policy", obs: th.Tensor, noise: th.Tensor) -> PlanResult:
    """
    :func:`sb3_criticpi2.planner.plan` through the policy's modules (not the folded copies of
    :mod:`sb3_criticpi2.planning_networks`: inductor fuses the normalisers itself), with the
    non-finite guard on every iteration (no read of the scores on the host, which would split the graph).

    :param policy: the policy
    :param obs: (B, obs_dim)
    :param noise: (M, B, K, P, A), see :func:`sb3_criticpi2.planner.draw_noise`
    :return: the plan
    """
    return plan(
        obs,
        policy.actor,
        policy.dynamics,
        policy.outcome,
        policy.critic.bounded,
        policy.planner_config,
        policy.gamma,
        None,
        noise=noise,
        read_scores=False,
    )


class CompiledPlanner:
    """
    The compiled plan of one policy, with the eager fallback.

    :param device: the device the policy plans on (``cpp_wrapper`` on a CPU)
    """

    def __init__(self, device: th.device):
        self.device = device
        options = {"cpp_wrapper": True} if device.type == "cpu" else None
        self._compiled = th.compile(_plan_with_modules, dynamic=False, fullgraph=True, options=options)
        self.failure: str | None = None  # why compiling failed; the eager planner serves from then on
        self.first_call_seconds: dict[int, float] = {}  # batch size -> seconds of its first call (compilation)

    def __call__(self, policy: "CriticPI2Policy", obs: th.Tensor, noise: th.Tensor) -> PlanResult | None:
        """
        :param policy: the policy
        :param obs: (B, obs_dim)
        :param noise: (M, B, K, P, A)
        :return: the plan, or None where compilation failed (now or before)
        """
        if self.failure is not None:
            return None
        batch = obs.shape[0]
        first = batch not in self.first_call_seconds
        start = time.perf_counter()
        try:
            result = self._compiled(policy, obs, noise)
        except Exception as error:  # inductor and dynamo raise many kinds; all mean "use the eager planner"
            self.failure = f"{type(error).__name__}: {str(error).strip().splitlines()[0] if str(error).strip() else ''}"
            logger.warning("compile_planner: compiling the planner failed (%s); planning eagerly from now on", self.failure)
            return None
        if first:
            self.first_call_seconds[batch] = time.perf_counter() - start
        return PlanResult(*result)
