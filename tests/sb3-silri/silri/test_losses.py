"""Each SiLRI loss against a value computed by hand, as pure functions and inside a learner step."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_silri import SiLRI
from sb3_silri.common.losses import gripper_bc_loss, td_loss
from sb3_silri.silri.constraints import PaperConstraint, constraint_distance
from sb3_silri.silri.losses import actor_loss, behavior_nll_loss, lagrange_loss


def t(values):
    return th.tensor(values, dtype=th.float32)


def test_td_loss_eq9():
    current = (t([[1.0], [2.0]]), t([[1.5], [2.5]]))
    next_q = (t([[3.0], [1.0]]), t([[2.0], [4.0]]))
    # target = r + γ(1-d)·min_j Q̂_j = [0.5 + 0.9·2, -1 + 0] = [2.3, -1]
    # Σ_k mean (target - Q_k)² = (1.3² + 3²)/2 + (0.8² + 3.5²)/2 = 5.345 + 6.445
    loss = td_loss(current, next_q, t([[0.5], [-1.0]]), t([[0.0], [1.0]]), 0.9)
    assert loss.item() == pytest.approx(11.79, abs=1e-5)


def test_td_loss_does_not_backpropagate_into_targets():
    next_q = t([[3.0]]).requires_grad_()
    current = t([[1.0]]).requires_grad_()
    td_loss((current,), (next_q,), t([[0.0]]), t([[0.0]]), 0.9).backward()
    assert next_q.grad is None
    assert current.grad.item() == pytest.approx(2 * (1.0 - 2.7))


def test_actor_loss_eq10():
    q = t([[2.0], [-1.0]])
    actions = t([[0.5, 0.0], [0.0, 0.0]])
    mean = t([[0.0, 0.0], [0.0, 1.0]])
    lagrange = t([[1.0], [0.5]])
    distance = constraint_distance(actions, mean, "squared")
    # ‖π-μβ‖² = [0.25, 1]; [(-2 + 1·0.25)/2, (1 + 0.5·1)/1.5] = [-0.875, 1.0]
    assert actor_loss(q, distance, lagrange).item() == pytest.approx(0.0625, abs=1e-6)
    # w/o RL: behavior cloning only, mean ‖π-μβ‖²
    assert actor_loss(q, distance, lagrange, rl_term=False).item() == pytest.approx(0.625, abs=1e-6)
    # λ = 0 (w/o BC): TD3's -Q
    assert actor_loss(q, distance, th.zeros(2, 1)).item() == pytest.approx(-0.5, abs=1e-6)


def test_lagrange_loss_eq11():
    lagrange = t([[1.0], [2.0]])
    distance = t([[0.5], [0.1]])
    std_mean = t([[0.1], [0.2]])
    constraint = PaperConstraint("squared", n_continuous_actions=2, relaxation=0.1)  # κ = 2 continuous dims
    slack = constraint.slack(distance, std_mean.expand(2, 2), constraint.tolerance(std_mean.expand(2, 2)))
    # slack = D - κσ̄ - c = [0.5 - 0.2 - 0.1, 0.1 - 0.4 - 0.1] = [0.2, -0.4]; mean(-λ·slack) = mean(-0.2, 0.8)
    assert slack.flatten().tolist() == pytest.approx([0.2, -0.4], abs=1e-6)
    assert lagrange_loss(lagrange, slack).item() == pytest.approx(0.3, abs=1e-6)


def test_behavior_nll_eq12():
    # -log N(1; 0, 1) - log N(0.5; 0, 0.5) = (0.5 + ½ln2π) + (0.5 + ln 0.5 + ½ln2π)
    expected = 1.0 - math.log(2.0) + math.log(2.0 * math.pi)
    assert behavior_nll_loss(t([[0.0, 0.0]]), t([[1.0, 0.5]]), t([[1.0, 0.5]])).item() == pytest.approx(expected, abs=1e-5)


def test_gripper_cross_entropy():
    logits = t([[0.0, math.log(3.0)], [0.0, math.log(3.0)]])
    # open (index 1) has probability 3/4, close (index 0) 1/4
    loss = gripper_bc_loss(logits, th.tensor([1, 0]))
    assert loss.item() == pytest.approx(-(math.log(0.75) + math.log(0.25)) / 2, abs=1e-6)


def test_gripper_cross_entropy_over_three_commands():
    # close / stay / open with probabilities 1/6, 2/6, 3/6: targets stay and open
    logits = t([[0.0, math.log(2.0), math.log(3.0)]] * 2)
    loss = gripper_bc_loss(logits, th.tensor([1, 2]))
    assert loss.item() == pytest.approx(-(math.log(2 / 6) + math.log(3 / 6)) / 2, abs=1e-6)


def _set_output(layer: th.nn.Linear, bias: float | list[float]) -> None:
    with th.no_grad():
        layer.weight.zero_()
        layer.bias.copy_(th.as_tensor(bias, dtype=th.float32))


@pytest.mark.parametrize(("distance_kind", "relaxation"), [("squared", 0.1), ("norm", 0.2)])
def test_learner_step_logs_hand_computed_losses(distance_kind, relaxation):
    """One learner step on a one-transition D_R and a one-transition D_I, with networks fixed to constants."""
    env = gym.make("Pendulum-v1")
    model = SiLRI(
        "MlpPolicy",
        env,
        learning_rate=1e-12,  # so that each update leaves the networks (and the next loss) where they were
        batch_size=1,
        intervention_batch_size=1,
        behavior_kwargs=dict(pretrain_steps=0),
        critic_updates_per_step=1,
        constraint=distance_kind,
        constraint_kwargs=dict(relaxation=relaxation),
        policy_kwargs=dict(lagrange_output_init="zero"),  # λ = softplus(0) in every state
        seed=0,
    )
    model.set_logger(configure(None, []))
    obs = np.zeros((2, 3), dtype=np.float32)
    model.replay_buffer.add(obs[:1], obs[:1], np.array([[0.2]]), np.array([-0.05]), np.array([0.0]), [{}])
    model.add_demonstration(obs, actions=np.array([[1.0]]), rewards=np.array([10.0]), terminations=np.array([True]))
    model._behavior_pretrain_pending = False
    model.n_behavior_updates = 1  # β counts as fitted: the imitation terms are on

    _set_output(model.critic.qf0[-1], 1.0)
    _set_output(model.critic.qf1[-1], 2.0)
    _set_output(model.critic_target.qf0[-1], 3.0)
    _set_output(model.critic_target.qf1[-1], 4.0)
    _set_output(model.actor.mu[-2], math.atanh(0.5))  # π(s) = 0.5 (normalised)
    _set_output(model.behavior.mean_head, math.atanh(-0.5))  # μβ(s) = -0.5
    _set_output(model.behavior.log_std_head, math.log(0.2))  # σβ(s) = 0.2
    model.train(gradient_steps=1, batch_size=1)
    logged = model.logger.name_to_value

    gamma = 0.97
    targets = [-0.05 + gamma * 3.0, 10.0]  # D_R: bootstraps on min(3, 4); D_I: terminal success
    expected_critic = sum(np.mean([(target - q) ** 2 for target in targets]) for q in (1.0, 2.0))
    assert logged["train/critic_loss"] == pytest.approx(expected_critic, rel=1e-6)

    lam, distance = math.log(2.0), 1.0  # softplus(0); (0.5 - (-0.5))² and |0.5 - (-0.5)| are both 1
    assert logged["train/actor_loss"] == pytest.approx((-1.0 + lam * distance) / (lam + 1.0), rel=1e-5)
    assert logged["train/lambda_mean"] == pytest.approx(lam, rel=1e-6)
    # κ = 1 continuous action dim: slack = 1 - 0.2 - c
    slack = 1.0 - 0.2 - relaxation
    assert logged["train/constraint_slack"] == pytest.approx(slack, rel=1e-5)
    assert logged["train/lagrange_loss"] == pytest.approx(-lam * slack, rel=1e-5)
    assert logged["train/q_mean"] == pytest.approx(1.0, rel=1e-6)
