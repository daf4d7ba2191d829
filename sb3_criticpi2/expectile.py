"""
The critic's loss: expectile regression of its targets (Newey and Powell 1987; IQL, Kostrikov et al. 2022).

The critic fits eq. 15's V-trace targets ``v`` with the asymmetric square::

    L(V) = mean( 2 |tau - 1(v - V < 0)| (v - V)^2 )

``tau = 0.5`` is the mean squared error, and V is the targets' mean. Above 0.5, targets above the
prediction weigh more, and V fits the ``tau``-expectile of the targets at each state: it leans
from the value of the exploring behaviour that collected the data (noise on the planner's
actions) towards that of its better draws. ``critic_expectile`` of
:class:`sb3_criticpi2.CriticPI2` sets ``tau``; what it returns is in docs/experiments.md.
"""

import torch as th
from torch.nn import functional as F


def expectile_loss(predicted: th.Tensor, targets: th.Tensor, expectile: float, weights: th.Tensor | None = None) -> th.Tensor:
    """
    :param predicted: the critic's values ``V(x_s)``, shape (batch,)
    :param targets: their targets ``v_s``, shape (batch,), without a gradient
    :param expectile: ``tau`` in (0, 1); 0.5 is the mean squared error
    :param weights: optional weight of each row, shape (batch,), all >= 0 and not all 0: the loss is
        then the weighted mean over rows, ``sum(w L_s) / sum(w)``. None: every row weighs 1
    :return: the loss, a scalar
    """
    if expectile == 0.5 and weights is None:
        return F.mse_loss(predicted, targets)  # the same loss, and the same rounding as before the option
    diff = targets - predicted  # (batch,)
    asymmetry = th.where(diff < 0, 1.0 - expectile, expectile)  # (batch,)
    if weights is None:
        return 2.0 * (asymmetry * diff.square()).mean()  # the rounding of the option's first version
    return 2.0 * (weights * asymmetry * diff.square()).sum() / weights.sum()
