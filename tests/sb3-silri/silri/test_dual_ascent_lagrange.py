"""Issue 15's multiplier by per-state projected dual ascent, beside Eq. (11)'s gradient."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_silri import SiLRI
from sb3_silri.silri.constraints import dual_ascent_lagrange_loss, softplus_inverse
from sb3_silri.silri.losses import lagrange_loss


def t(values) -> th.Tensor:
    return th.tensor(values, dtype=th.float32)


def test_softplus_inverse_inverts_softplus_also_for_large_values():
    values = t([1e-3, 0.5, 3.0, 40.0])
    np.testing.assert_allclose(th.nn.functional.softplus(softplus_inverse(values)).numpy(), values.numpy(), rtol=1e-5)


def test_dual_ascent_loss_equals_the_hand_computed_value():
    logit, slack = t([[0.0], [-3.0]]), t([[0.5], [-2.0]])
    loss = dual_ascent_lagrange_loss(logit, slack, 2.0, 0.1, 1e-3, 10.0)
    # λ = softplus(z) = ln 2 and ln(1 + e^−3); next iterates ln 2 + 0.1·0.25 and max(ln(1 + e^−3) − 0.1, 1e-3) = 1e-3.
    first_target = math.log(math.expm1(math.log(2.0) + 0.025))
    second_target = math.log(math.expm1(1e-3))
    expected = ((0.0 - first_target) ** 2 + (-3.0 - second_target) ** 2) / 2
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    # A violation beyond the ceiling is held at it.
    capped = dual_ascent_lagrange_loss(t([[0.0]]), t([[1e6]]), 1.0, 0.1, 1e-3, 10.0)
    assert capped.item() == pytest.approx(math.log(math.expm1(10.0)) ** 2, rel=1e-5)


def _two_state_lambda(start_logit: float) -> tuple[SiLRI, th.Tensor]:
    model = SiLRI("MlpPolicy", gym.make("Pendulum-v1"), seed=0, policy_kwargs=dict(lagrange_output_init="zero"))
    with th.no_grad():
        model.lagrange.output.bias.fill_(start_logit)
    return model, th.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _train(model: SiLRI, obs: th.Tensor, loss_of, updates: int) -> th.Tensor:
    optimizer = th.optim.Adam(model.lagrange.parameters(), lr=3e-4)
    for _ in range(updates):
        loss = loss_of(model)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.lagrange(obs).detach().squeeze(1)


def test_a_bounded_step_clips_the_relative_slack_to_the_bound():
    logit, slack = t([[0.0], [0.0], [0.0]]), t([[10.0], [0.4], [-6.0]])
    # Tolerance 2: relative slack 5, 0.2 and −3, clipped to 1, 0.2 and −1; λ = ln 2 everywhere, η = 0.1.
    bounded = dual_ascent_lagrange_loss(logit, slack, 2.0, 0.1, 1e-3, 10.0, step_bound=1.0)
    targets = [math.log(math.expm1(math.log(2.0) + step)) for step in (0.1, 0.02, -0.1)]
    assert bounded.item() == pytest.approx(sum(target**2 for target in targets) / 3, rel=1e-5)
    unbounded = dual_ascent_lagrange_loss(logit, slack, 2.0, 0.1, 1e-3, 10.0)
    targets = [math.log(math.expm1(math.log(2.0) + step)) for step in (0.5, 0.02, -0.3)]
    assert unbounded.item() == pytest.approx(sum(target**2 for target in targets) / 3, rel=1e-5)


def test_a_bounded_step_keeps_one_far_violation_from_lifting_lambda_over_satisfied_neighbours():
    # Four states the network cannot tell apart (one observation), as the interleaved violated and satisfied states of
    # FetchPickAndPlace's approach: one violated by 20 tolerances, three satisfied by half of theirs. The network fits
    # the mean target: unbounded, the mean relative slack (20 − 1.5)/4 > 0 lifts λ for all four; bounded to ±1 it is
    # (1 − 1.5)/4 < 0 and λ falls.
    obs = th.zeros((4, 3))
    slack = t([[20.0], [-0.5], [-0.5], [-0.5]])
    start = math.log(2.0)

    def shared_lambda(step_bound: float | None) -> float:
        fresh = _two_state_lambda(0.0)[0]
        loss = lambda m: dual_ascent_lagrange_loss(m.lagrange.logit(obs), slack, 1.0, 0.01, 1e-3, 10.0, step_bound)  # noqa: E731
        after = _train(fresh, obs, loss, 200)
        assert th.allclose(after, after[0].expand(4))
        return after[0].item()

    assert shared_lambda(None) > start + 0.2
    assert shared_lambda(1.0) < start - 0.02


@pytest.mark.parametrize("step_bound", [None, 1.0])
def test_dual_ascent_raises_lambda_where_violated_and_lowers_it_where_it_holds(step_bound):
    model, obs = _two_state_lambda(0.0)
    slack, tolerance = t([[1.0], [-1.0]]), 1.0  # state 0 violated by its whole tolerance, state 1 at π = μβ
    after = _train(
        model,
        obs,
        lambda m: dual_ascent_lagrange_loss(m.lagrange.logit(obs), slack, tolerance, 0.01, 1e-3, 10.0, step_bound),
        100,
    )
    start = math.log(2.0)
    assert after[0].item() > start + 0.5 and after[1].item() < start - 0.4


def test_dual_ascent_moves_lambda_in_proportion_to_the_violation_where_eq_11_under_adam_does_not():
    # λ ≈ 0.005 in both states (softplus(−5.3)), state 0 violated by its whole tolerance or by a tenth of it, 300
    # updates with the same optimizer and learning rate for both forms.
    def after(form: str, violation: float) -> th.Tensor:
        model, obs = _two_state_lambda(-5.3)
        slack = t([[violation], [-1.0]])
        if form == "dual_ascent":
            return _train(
                model, obs, lambda m: dual_ascent_lagrange_loss(m.lagrange.logit(obs), slack, 1.0, 0.01, 1e-3, 10.0), 300
            )
        # κσ̄β + c = 1 with κ = 1, σ̄β = 1, c = 0
        return _train(model, obs, lambda m: lagrange_loss(m.lagrange(obs), slack), 300)

    whole, tenth = after("dual_ascent", 1.0), after("dual_ascent", 0.1)
    # Never beyond the ideal iterate 0.005 + 300·η·violation, back from the floor, and about 10 × slower for a
    # 10 × smaller violation; the satisfied state stays at the floor.
    assert 0.5 < whole[0].item() <= 0.005 + 3.0 and tenth[0].item() <= 0.005 + 0.3
    assert whole[0].item() > 4 * tenth[0].item()
    assert whole[1].item() == pytest.approx(1e-3, rel=0.05)
    # Eq. (11)'s gradient under Adam: the step follows the gradient's sign, not its size, so a tenth of the violation
    # drives λ just as far (to ~18 here, with no bound); at the paper's λ learning rate (3e-6) the same sign-following
    # is 100 × slower in both directions.
    gradient_whole, gradient_tenth = after("gradient", 1.0), after("gradient", 0.1)
    assert gradient_whole[0].item() > 5.0 and gradient_tenth[0].item() > 0.9 * gradient_whole[0].item()


@pytest.mark.slow
@pytest.mark.parametrize("constraint", ["standardized", "spread"])
def test_dual_ascent_silri_trains_and_logs_lambda_where_violated_and_satisfied(constraint):
    model = SiLRI(
        "MlpPolicy",
        gym.make("Pendulum-v1", max_episode_steps=20),
        learning_starts=10,
        constraint=constraint,
        lagrange_update="dual_ascent",
        seed=0,
    )
    model.add_demonstration(np.zeros((21, 3), np.float32), np.full((20, 1), 0.5, np.float32), np.zeros(20), np.zeros(20, bool))
    model.learn(40)
    logged = model.logger.name_to_value
    assert 0.0 <= logged["train/violated_fraction"] <= 1.0
    assert "train/lambda_where_violated" in logged or "train/lambda_where_satisfied" in logged
    assert all(th.isfinite(parameter).all() for parameter in model.policy.parameters())


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(lagrange_update="pid"), "lagrange_update must be one of"),
        (dict(floor=0.0), "need 0 < floor < ceiling"),
        (dict(floor=2.0, ceiling=1.0), "need 0 < floor < ceiling"),
        (dict(step_size=0.0), "step_size must be > 0"),
        (dict(step_bound=0.0), "step_bound must be > 0 or None"),
    ],
)
def test_bad_dual_ascent_settings_are_refused(kwargs, message):
    update = kwargs.pop("lagrange_update", "dual_ascent")
    with pytest.raises(ValueError, match=message):
        SiLRI("MlpPolicy", gym.make("Pendulum-v1"), lagrange_update=update, constraint_kwargs=kwargs)


def test_the_papers_update_refuses_the_dual_ascent_settings():
    # Settings of another λ update are a mistake to name, not a silent no-op.
    with pytest.raises(ValueError, match=r"\['step_size'\] are not settings of constraint='norm'.*lagrange_update='gradient'"):
        SiLRI("MlpPolicy", gym.make("Pendulum-v1"), constraint_kwargs=dict(step_size=0.5))
