"""
The six-env suite on which the class defaults are judged against SAC: the paper's two pendulums and
four envs without known reward functions (Critic PI2 learns reward and termination there).

``python -m sb3_criticpi2.benchmark --suite`` runs Critic PI2 and SAC on it with these budgets and
evaluation intervals, and :mod:`sb3_criticpi2.report` adds a suite section.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class SuiteEnv:
    """Budget and evaluation interval of one env of the suite."""

    budget: int  # env steps per run
    eval_freq: int  # env steps between evaluations (5 deterministic episodes each)


SUITE: dict[str, SuiteEnv] = {
    "InvertedPendulum-v5": SuiteEnv(10_000, 250),
    "InvertedDoublePendulum-v5": SuiteEnv(20_000, 500),
    "Pendulum-v1": SuiteEnv(10_000, 500),
    "Reacher-v5": SuiteEnv(20_000, 1_000),
    "Hopper-v5": SuiteEnv(50_000, 2_500),
    "HalfCheetah-v5": SuiteEnv(50_000, 2_500),
}
SUITE_ALGOS = ("criticpi2", "sac")
# Shares of the budget at which the suite table reads the return.
BUDGET_FRACTIONS = (0.1, 0.25, 0.5, 1.0)
