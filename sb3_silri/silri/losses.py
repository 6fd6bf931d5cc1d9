"""SiLRI's own losses: the actor's (Eq. 10), the multiplier's (Eq. 11) and β's (Eq. 12)."""

import torch as th


def actor_loss(q_values: th.Tensor, distance: th.Tensor, lagrange: th.Tensor, rl_term: bool = True) -> th.Tensor:
    """
    Actor loss, Eq. (10) (``eqn:actor_loss``): ``mean_s[(−Q(s, π(s)) + λ(s)·d(π(s), μβ(s))) / (λ(s) + 1)]``, λ and β
    held fixed; with ``rl_term=False`` the Q term is dropped and the loss is ``mean d(π(s), μβ(s))`` (the paper's
    "w/o RL" ablation).

    :param q_values: Q(s, π(s)), the minimum over the twin critics, shape (batch, 1)
    :param distance: The constraint's distance of π(s) from μβ(s), with π's gradient, shape (batch, 1)
    :param lagrange: λ(s) ≥ 0, shape (batch, 1)
    :param rl_term: Whether the Q term takes part
    :return: The scalar loss
    """
    if not rl_term:
        return distance.mean()
    lagrange = lagrange.detach()
    return ((-q_values + lagrange * distance) / (lagrange + 1.0)).mean()


def behavior_nll_loss(mean: th.Tensor, std: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """
    Behavior-policy loss, Eq. (12) (``eqn:beta_loss``): ``−mean_{(s,a)∈D_I} log β(a|s)`` for the diagonal Gaussian
    β = N(μβ(s), σβ(s)²), summed over the continuous action dimensions.

    :param mean: μβ(s), shape (batch, n)
    :param std: σβ(s), shape (batch, n)
    :param actions: Human actions (normalised to [-1, 1]), shape (batch, n)
    :return: The scalar loss
    """
    return -th.distributions.Normal(mean, std).log_prob(actions).sum(dim=1).mean()


def lagrange_loss(lagrange: th.Tensor, slack: th.Tensor) -> th.Tensor:
    """
    Loss of the state-wise Lagrange multiplier, Eq. (11) (``eqn:lag_loss``): ``mean_s[−λ(s)·slack(s)]`` with
    ``slack(s) = d(π(s), μβ(s)) − tolerance(s)`` (:meth:`Constraint.slack`; the paper's ‖π − μβ‖² − κ·σ̄β − c), π and
    β held fixed. Gradient descent raises λ(s) where the constraint is violated and lowers it where it holds.

    :param lagrange: λ(s), shape (batch, 1)
    :param slack: The constraint's slack per state, shape (batch, 1)
    :return: The scalar loss
    """
    return (-lagrange * slack.detach()).mean()
