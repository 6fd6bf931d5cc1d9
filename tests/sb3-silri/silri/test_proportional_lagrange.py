"""Issue 15's fifth variant: the actor's multiplier with a per-state proportional term, max(0, λ(s) + K_p·r(s))."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from conftest import pendulum_silri_after_40_steps
from sb3_silri import SiLRI
from sb3_silri.silri.constraints import constraint_distance, proportional_lagrange
from sb3_silri.silri.losses import actor_loss

THIRD_VARIANT = dict(constraint="spread", lagrange_update="dual_ascent")


def test_proportional_lagrange_by_hand():
    lagrange = th.tensor([[0.3], [0.3], [0.0], [2.0]])
    relative_slack = th.tensor([[-0.5], [0.5], [-0.2], [-1.0]])
    # 0.3 − 0.5 → 0 (clearly inside: no imitation weight), 0.3 + 0.5, 0 − 0.2 → 0, 2 − 1 (held high enough to stay).
    expected = [[0.0], [0.8], [0.0], [1.0]]
    np.testing.assert_allclose(proportional_lagrange(lagrange, relative_slack, 1.0).numpy(), expected, atol=1e-7)
    np.testing.assert_allclose(proportional_lagrange(lagrange, relative_slack, 2.0).numpy(), [[0], [1.3], [0], [0]], atol=1e-7)


def _model(**kwargs) -> SiLRI:
    model = SiLRI("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=20), learning_starts=10, seed=0, **kwargs)
    model.add_demonstration(np.zeros((21, 3), np.float32), np.full((20, 1), 0.5, np.float32), np.zeros(20), np.zeros(20, bool))
    return model


@pytest.mark.slow
def test_the_actor_weighs_imitation_by_the_proportional_multiplier_of_its_own_action():
    model = _model(**THIRD_VARIANT, constraint_kwargs=dict(proportional_gain=1.0))
    model.learn(40)
    obs = th.as_tensor(np.random.default_rng(1).normal(size=(64, 3)), dtype=th.float32)
    mean, std, lagrange, _ = model._imitation_targets(obs)
    with th.no_grad():
        actions = model.actor(obs)
        bound = model.constraint.tolerance(std)
        relative = (((actions - mean) ** 2).sum(dim=1, keepdim=True) - bound) / bound
        expected_multiplier = (lagrange + relative).clamp_min(0.0)
        q = th.min(th.cat(model.critic(obs, actions), dim=1), dim=1, keepdim=True).values
        expected_loss = (
            (-q + expected_multiplier * ((actions - mean) ** 2).sum(dim=1, keepdim=True)) / (expected_multiplier + 1)
        ).mean()
    multiplier = model.actor_lagrange(obs, lagrange, mean, std)
    np.testing.assert_allclose(multiplier.numpy(), expected_multiplier.numpy(), rtol=1e-5, atol=1e-7)
    # Where the state is violated the actor is held harder than λ alone; clearly inside, by less or not at all.
    violated, inside = relative > 0, relative < -lagrange
    assert violated.any() and inside.any()
    assert (multiplier[violated] > lagrange[violated]).all() and (multiplier[inside] == 0).all()
    # The actor update uses it: given λ, its loss is Eq. (10) with λ_π in place of λ.
    assert model._actor_step(obs, mean, lagrange, std)["actor_loss"] == pytest.approx(expected_loss.item(), rel=1e-5)


def test_no_imitation_gradient_flows_where_the_state_is_clearly_inside_its_bound():
    actions = th.tensor([[0.1], [0.9]], requires_grad=True)
    mean = th.zeros(2, 1)
    bound = th.tensor([[0.25], [0.25]])  # radius 0.5: the first action lies inside, the second outside
    relative = (constraint_distance(actions.detach(), mean) - bound) / bound
    multiplier = proportional_lagrange(th.tensor([[0.5], [0.5]]), relative, 1.0)
    # r = (0.01 − 0.25)/0.25 = −0.96 → max(0, 0.5 − 0.96) = 0; r = (0.81 − 0.25)/0.25 = 2.24 → 2.74.
    np.testing.assert_allclose(multiplier.numpy(), [[0.0], [2.74]], rtol=1e-5)
    loss = actor_loss(th.zeros(2, 1), constraint_distance(actions, mean), multiplier)
    loss.backward()
    # With Q flat, the only gradient is imitation's: none on the first state, 2·λ_π·(π − μβ)/(λ_π + 1)/2 on the second.
    assert actions.grad[0].item() == 0.0
    assert actions.grad[1].item() == pytest.approx(2 * 2.74 * 0.9 / 3.74 / 2, rel=1e-5)


@pytest.mark.slow
def test_the_option_changes_only_the_actor_and_leaves_the_default_as_it_was():
    default = pendulum_silri_after_40_steps(**THIRD_VARIANT)
    unset = pendulum_silri_after_40_steps(**THIRD_VARIANT, constraint_kwargs=dict(proportional_gain=None))
    proportional = pendulum_silri_after_40_steps(**THIRD_VARIANT, constraint_kwargs=dict(proportional_gain=1.0))
    for name, parameter in default.policy.state_dict().items():
        assert th.equal(parameter, unset.policy.state_dict()[name]), name
    changed = [
        name
        for name, parameter in default.actor.state_dict().items()
        if not th.equal(parameter, proportional.actor.state_dict()[name])
    ]
    assert changed, "the proportional term did not reach the actor"
    assert "train/lambda_actor_mean" in proportional.logger.name_to_value
    assert "train/lambda_actor_mean" not in default.logger.name_to_value


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(constraint_kwargs=dict(proportional_gain=0.0)), "proportional_gain must be > 0 or None"),
        (
            dict(lagrange_update="constant", constraint_kwargs=dict(proportional_gain=1.0, value=0.5)),
            r"\['proportional_gain'\] are not settings",
        ),
    ],
)
def test_bad_proportional_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SiLRI("MlpPolicy", gym.make("Pendulum-v1"), **kwargs)
