"""
The default weight of the actor's value gradient and how often it runs, from the action dimension.

Besides imitating the planner's expert actions, the actor can climb the one-step model return
``Q(s, pi(s)) = r + gamma (1 - done) V(s')`` (``actor_value_gradient``, docs/algorithm.md).
``actor_value_gradient="auto"`` (the default) turns it on where the action has more than one
dimension::

    alpha = 0    for a one-dimensional action
    alpha = 2.5  otherwise

Why the dimension, as we read the runs (not measured apart): the planner draws ``K = 32`` first
actions around the actor's. On a line they cover the action space densely, so the expert is already
near the model's best and the gradient mostly adds the critic's errors: InvertedPendulum-v5 took off
later with it. In more dimensions the same ``K`` candidates leave most directions unsampled, and the
gradient points along the ones they miss.

Seeds 0-4 at the budget's end, imitation only against ``alpha = 2.5`` (docs/algorithm.md):

- HalfCheetah-v5 (6 dimensions): 2,456 against 3,612, higher on each seed (seeds 5-7: 1,737
  against 2,863, lower on seed 7);
- Reacher-v5 (2): -5.4 against -5.3;
- Hopper-v5 (3): 856 against 636, lower on 3 of 5 (imitation only, seed 0 began to hop).

``value_gradient_delay="auto"`` (the default) runs the term on every other update, at twice the
weight, where the action has three or more dimensions, and on every update otherwise::

    d = 1  for one or two dimensions
    d = 2  otherwise

It keeps the term's share of the actor's gradient at half its cost: an update costs 20.2 ms instead
of 23.9 on HalfCheetah-v5 and 22.3 instead of 25.5 on Hopper-v5 (``benchmarks/update_cost.py``).
At the budget's end, ``d = 2`` against every update (docs/algorithm.md), draws at less cost on
three or more dimensions:

- HalfCheetah-v5 (6 dimensions): seeds 0-4 4,772 against 3,612, seeds 5-9 2,762 against 3,557;
  seeds 0-9 3,767 against 3,585, higher on 7 of 10;
- Hopper-v5 (3), its entry: seeds 0-4 2,200 against 2,265, higher on 3 of 5;
- Reacher-v5 (2), its entry: -5.4 against -4.4, lower on 4 of 5, hence every update below three.
"""

# alpha where the action has two or more dimensions (HalfCheetah-v5, seeds 0-4, docs/experiments.md).
VALUE_GRADIENT_WEIGHT = 2.5
# d where the action has three or more dimensions (HalfCheetah-v5 seeds 0-9 and Hopper-v5 seeds 0-4 drew at less cost).
VALUE_GRADIENT_DELAY = 2


def value_gradient_for_action_dim(action_dim: int) -> float:
    """
    :param action_dim: the number of action dimensions
    :return: the weight of the actor's value gradient, 0 for one dimension and 2.5 for more
    """
    return 0.0 if action_dim <= 1 else VALUE_GRADIENT_WEIGHT


def value_gradient_delay_for_action_dim(action_dim: int) -> int:
    """
    :param action_dim: the number of action dimensions
    :return: the value gradient's delay, 1 (every update) for one or two dimensions and 2 for more
    """
    return 1 if action_dim <= 2 else VALUE_GRADIENT_DELAY
