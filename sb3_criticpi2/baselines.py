"""
The planning baselines of the paper, as configurations of :class:`~sb3_criticpi2.CriticPI2`.

Both learn the same models the same way (delta dynamics, actor by imitation of the executed plans);
only the planner differs (see :mod:`sb3_criticpi2.planner`, one core for all three):

- :class:`PI2`: open-loop action sequences of horizon ``H = 50`` perturbed with Gaussian noise,
  M path-integral iterations, Monte Carlo scoring over H (eq. 14), no greedy keep-best; the first
  action of the final mean is executed. No critic is used, so none is trained.
- :class:`MPC`: random shooting (Nagabandi et al. 2018): ``K = 1000`` uniform sequences of horizon
  50, one iteration, the best sequence's first action.
"""

from typing import Any

from stable_baselines3.common.type_aliases import GymEnv

from sb3_criticpi2.criticpi2 import CriticPI2
from sb3_criticpi2.policies import CriticPI2Policy


class PI2(CriticPI2):
    """
    Plain PI2 with a learned model: horizon-50 open-loop sequences, Monte Carlo scoring, no critic,
    no greedy keep-best. Every other argument is :class:`~sb3_criticpi2.CriticPI2`'s.

    :param policy: The policy model to use (``"MlpPolicy"``)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param horizon: H, length of the planned sequences
    :param use_critic: bootstrap with V after H steps (False: Monte Carlo, eq. 14)
    :param greedy: execute the best sequence seen instead of the final mean
    :param open_loop: optimise whole action sequences
    :param kwargs: the other arguments of :class:`~sb3_criticpi2.CriticPI2`
    """

    def __init__(
        self,
        policy: str | type[CriticPI2Policy],
        env: GymEnv | str,
        horizon: int = 50,
        use_critic: bool = False,
        greedy: bool = False,
        open_loop: bool = True,
        **kwargs: Any,
    ):
        super().__init__(policy, env, horizon=horizon, use_critic=use_critic, greedy=greedy, open_loop=open_loop, **kwargs)


class MPC(CriticPI2):
    """
    Random-shooting MPC with a learned model (Nagabandi et al. 2018): K uniform action sequences of
    horizon H, one iteration, the best sequence's first action; Monte Carlo scoring, no critic.
    Every other argument is :class:`~sb3_criticpi2.CriticPI2`'s.

    :param policy: The policy model to use (``"MlpPolicy"``)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param n_samples: K, sequences per step
    :param n_iterations: iterations (1: plain random shooting)
    :param horizon: H, length of the sequences
    :param use_critic: bootstrap with V after H steps (False: Monte Carlo, eq. 14)
    :param greedy: execute the best sequence (random shooting) rather than the weighted mean
    :param open_loop: sequences are whole open-loop plans
    :param sampling: ``"uniform"`` over the action box
    :param kwargs: the other arguments of :class:`~sb3_criticpi2.CriticPI2`
    """

    def __init__(
        self,
        policy: str | type[CriticPI2Policy],
        env: GymEnv | str,
        n_samples: int = 1000,
        n_iterations: int = 1,
        horizon: int = 50,
        use_critic: bool = False,
        greedy: bool = True,
        open_loop: bool = True,
        sampling: str = "uniform",
        **kwargs: Any,
    ):
        super().__init__(
            policy,
            env,
            n_samples=n_samples,
            n_iterations=n_iterations,
            horizon=horizon,
            use_critic=use_critic,
            greedy=greedy,
            open_loop=open_loop,
            sampling=sampling,
            **kwargs,
        )
