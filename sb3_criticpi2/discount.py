"""
The default discount, from the env's episode limit.

Critic PI2 scores a candidate by a few imagined rewards plus ``gamma^n V(s_n)`` (eq. 13). The
weight of ``V`` grows with the effective horizon ``1 / (1 - gamma)``: with SAC's ``gamma = 0.99`` on
an env whose episodes end after 50 steps, ``V`` spans twice the episode and its noise outweighs the
rewards that tell the candidates apart. ``gamma="auto"`` (the default) takes the effective horizon
to a fifth of the episode limit ``T``, TD-MPC2's rule, and keeps SB3's 0.99 for long or unlimited
episodes::

    gamma = clip(1 - 5 / T, 0.9, 0.99)

50-step episodes (Reacher) get 0.9, 200 (Pendulum) 0.975, 500 and more 0.99. TD-MPC2 clips to
[0.95, 0.995]; on Reacher-v5 0.9 did better than 0.95 on each of seeds 0-4, and the cap of 0.99
keeps the settings measured on the 1000-step envs (docs/experiments.md).
"""

from stable_baselines3.common.vec_env import VecEnv

# The effective horizon 1 / (1 - gamma) is the episode limit over this.
EPISODE_FRACTION = 5
GAMMA_MIN = 0.9
GAMMA_MAX = 0.99


def discount_for_limit(limit: int | None) -> float:
    """
    :param limit: the env's episode limit in steps, or None where episodes are not limited
    :return: ``clip(1 - 5 / limit, 0.9, 0.99)``; 0.99 without a limit
    """
    if limit is None:
        return GAMMA_MAX
    return min(max(1.0 - EPISODE_FRACTION / limit, GAMMA_MIN), GAMMA_MAX)


def _positive_int(limit: object) -> int | None:
    return limit if isinstance(limit, int) and limit > 0 else None


def auto_arguments(arguments: tuple[str, ...]) -> str:
    """:return: the subject of a message about ``"auto"`` arguments, e.g. ``"gamma='auto' follows"``"""
    verb = "follows" if len(arguments) == 1 else "follow"
    return " and ".join(f"{argument}='auto'" for argument in arguments) + f" {verb}"


def episode_limit(env: VecEnv, arguments: tuple[str, ...] = ("gamma",)) -> int | None:
    """
    The episode limit of a VecEnv's envs: the env spec's ``max_episode_steps``, or a ``TimeLimit``
    wrapper's limit where the env has no spec.

    :param env: the training envs
    :param arguments: the ``"auto"`` arguments that asked, for the message
    :return: the limit in steps, or None where the envs have none
    :raise ValueError: where the envs have different limits (no single default fits them)
    """
    limits = [_positive_int(getattr(spec, "max_episode_steps", None)) for spec in env.get_attr("spec")]
    # A TimeLimit around an unregistered env has no spec. Asked through has_attr first: a
    # SubprocVecEnv worker dies on get_attr of an attribute its env lacks.
    if None in limits and env.has_attr("_max_episode_steps"):
        wrapper_limits = env.get_attr("_max_episode_steps")
        limits = [
            _positive_int(wrapper) if limit is None else limit for limit, wrapper in zip(limits, wrapper_limits, strict=True)
        ]
    limits = set(limits)
    if len(limits) > 1:
        raise ValueError(
            f"{auto_arguments(arguments)} the episode limit, but the envs have different limits "
            f"{sorted(limits, key=lambda x: (x is None, x))}; pass {' and '.join(arguments)} explicitly"
        )
    return limits.pop()
