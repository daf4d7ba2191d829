"""
The default exploration noise, from the env's episode limit.

In training, Critic PI2 executes the planner's action plus Gaussian noise (its std in the normalised
action box [-1, 1]). ``exploration_noise="auto"`` (the default) starts that std at ``0.5 * min(1, T / 200)``
for an episode limit ``T`` and lets it fall linearly to 0 at the end of ``learn``::

    noise(progress_remaining) = progress_remaining * 0.5 * min(1, T / 200)

Episodes of 200 steps and more (Pendulum, the MuJoCo locomotion and pendulum envs) and envs without a
limit start at 0.5; Reacher's 50-step episodes start at 0.125. Why both parts (docs/algorithm.md):

- 0.5 early shows the critic the states around the ones the planner visits (InvertedPendulum-v5 left
  its lean-and-drift stall on 8 of 10 seeds within 1,500 steps, against 0 of 5 with a constant 0.1);
  falling to 0 keeps the late episodes long and the evaluations in states the critic saw.
- Short episodes start often from the env's random initial states, which spread the data without
  the noise, and the noise costs a short episode's precision: on Reacher-v5 (seeds 0-4) 0.5 ended at
  -7.1 against -5.4 with 0.125.
"""

from stable_baselines3.common.utils import LinearSchedule

# The start of the noise schedule for episodes of at least FULL_NOISE_LIMIT steps (or no limit).
NOISE_START = 0.5
FULL_NOISE_LIMIT = 200


def noise_start_for_limit(limit: int | None) -> float:
    """
    :param limit: the env's episode limit in steps, or None where episodes are not limited
    :return: the noise std at the start of ``learn``, ``0.5 * min(1, limit / 200)``; 0.5 without a limit
    """
    if limit is None:
        return NOISE_START
    return NOISE_START * min(1.0, limit / FULL_NOISE_LIMIT)


def exploration_noise_for_limit(limit: int | None) -> LinearSchedule:
    """
    :param limit: the env's episode limit in steps, or None where episodes are not limited
    :return: the noise std as a schedule of the remaining progress: :func:`noise_start_for_limit` at the
        start of ``learn``, falling linearly to 0 at its end
    """
    return LinearSchedule(noise_start_for_limit(limit), 0.0, 1.0)
