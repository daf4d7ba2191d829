"""
The default weight of the actor's value gradient, from the action dimension.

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
"""

# alpha where the action has two or more dimensions (HalfCheetah-v5, seeds 0-4, docs/experiments.md).
VALUE_GRADIENT_WEIGHT = 2.5


def value_gradient_for_action_dim(action_dim: int) -> float:
    """
    :param action_dim: the number of action dimensions
    :return: the weight of the actor's value gradient, 0 for one dimension and 2.5 for more
    """
    return 0.0 if action_dim <= 1 else VALUE_GRADIENT_WEIGHT
