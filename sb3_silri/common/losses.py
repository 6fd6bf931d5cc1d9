"""Losses that more than one algorithm uses: the twin critics' TD loss, the squared action distance and behavior
cloning on it, and the gripper head's cross-entropy. Below every algorithm, so that none imports another."""

import torch as th
import torch.nn.functional as F


def td_loss(
    current_q_values: tuple[th.Tensor, ...],
    next_q_values: tuple[th.Tensor, ...],
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
) -> th.Tensor:
    """
    Temporal-difference loss of the twin critics, Eq. (9) (``eqn:q_loss``):
    ``Σ_k mean[(r + γ(1 − d)·min_j Q̂_j(s', π̂(s')) − Q_k(s, a))²]``.

    The paper prints the minimum over the online critics inside the square and no ``(1 − d)``; like the
    public implementations every online critic regresses onto the clipped double-Q target, and bootstrapping
    stops at terminations (successes end the episode).

    :param current_q_values: Q_k(s, a) of each online critic, each of shape (batch, 1)
    :param next_q_values: Q̂_j(s', π̂(s')) of each target critic, each of shape (batch, 1)
    :param rewards: Rewards, shape (batch, 1)
    :param dones: Termination flags (time-limit truncations already masked out), shape (batch, 1)
    :param discounts: γ, or per-sample discounts of shape (batch, 1) for n-step returns
    :return: The scalar loss
    """
    with th.no_grad():
        next_q = th.min(th.cat(next_q_values, dim=1), dim=1, keepdim=True).values
        target = rewards + (1.0 - dones) * discounts * next_q
    losses = [F.mse_loss(current_q, target) for current_q in current_q_values]
    return sum(losses[1:], losses[0])


def squared_action_distance(actions: th.Tensor, targets: th.Tensor) -> th.Tensor:
    """
    :param actions: Actions, shape (batch, n)
    :param targets: The actions they are compared with (μβ(s), the human's), shape (batch, n)
    :return: ``‖actions − targets‖²`` per state, shape (batch, 1): Eq. (3)'s distance as printed, and the
        behavior-cloning term of HG-DAgger, ConRFT and the actor's pre-training
    """
    return ((actions - targets) ** 2).sum(dim=1, keepdim=True)


def behavior_cloning_loss(actions: th.Tensor, human_actions: th.Tensor) -> th.Tensor:
    """
    The deterministic policy regressed onto the human's actions, ``mean ‖π(s) − a_human‖²``: HG-DAgger's objective
    (Kelly et al., 2019) and SiLRI's actor warm start.

    :param actions: π(s) over the continuous action dimensions, shape (batch, n)
    :param human_actions: The human's (normalised) actions, shape (batch, n)
    :return: The scalar loss
    """
    return squared_action_distance(actions, human_actions).mean()


def gripper_bc_loss(logits: th.Tensor, command_index: th.Tensor) -> th.Tensor:
    """
    Cross-entropy of the discrete gripper head against the human's gripper commands (spec §1: trained only by
    behavior cloning on D_I).

    :param logits: Gripper logits, shape (batch, n_commands)
    :param command_index: Index of the human's command among the head's commands
        (``GripperNetwork.command_index`` of the last normalised action dimension), shape (batch,)
    :return: The scalar loss
    """
    return F.cross_entropy(logits, command_index)
