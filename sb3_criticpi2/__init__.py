"""Critic PI2 for Stable-Baselines3: model-based planning with path integrals and a learned critic."""

from sb3_criticpi2.baselines import MPC, PI2
from sb3_criticpi2.buffers import CriticPI2ReplayBuffer
from sb3_criticpi2.callbacks import RolloutCheckpointCallback, RolloutEvalCallback
from sb3_criticpi2.criticpi2 import CriticPI2
from sb3_criticpi2.planner import PlannerConfig
from sb3_criticpi2.policies import CriticPI2Policy
from sb3_criticpi2.rewards import KNOWN_TASKS, register_task
from sb3_criticpi2.version import __version__

MlpPolicy = CriticPI2Policy

__all__ = [
    "KNOWN_TASKS",
    "MPC",
    "PI2",
    "CriticPI2",
    "CriticPI2Policy",
    "CriticPI2ReplayBuffer",
    "MlpPolicy",
    "PlannerConfig",
    "RolloutCheckpointCallback",
    "RolloutEvalCallback",
    "__version__",
    "register_task",
]
