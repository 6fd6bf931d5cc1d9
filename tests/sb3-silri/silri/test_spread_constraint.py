"""Issue 15's third variant: the paper's ‖π − μβ‖² against β's own q-spread (``constraint="spread"``)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_silri import SiLRI
from sb3_silri.silri.constraints import chi2_quantile, constraint_distance, spread_quantile
from sb3_silri.silri.losses import actor_loss


def t(values) -> th.Tensor:
    return th.tensor(values, dtype=th.float32)


@pytest.mark.parametrize("quantile", [0.5, 0.9, 0.99])
@pytest.mark.parametrize(
    "std",
    [[0.2], [0.1, 0.1, 0.1, 0.1], [0.3, 0.05, 0.05, 1e-5], [0.5, 0.2, 0.2, 0.1, 0.05, 0.02, 0.01], [1.0, 1e-5]],
)
def test_spread_quantile_is_within_6_percent_of_a_monte_carlo_quantile(std, quantile):
    sigma = th.tensor([std], dtype=th.float64)
    generator = th.Generator().manual_seed(0)
    draws = ((th.randn(400_000, len(std), generator=generator, dtype=th.float64) * sigma) ** 2).sum(dim=1)
    expected = th.quantile(draws, quantile).item()
    assert spread_quantile(sigma, quantile).item() == pytest.approx(expected, rel=0.06)


def test_spread_quantile_equals_the_hand_computed_value():
    # σ = (0.3, 0.3, 0): Σσ² = 0.18, Σσ⁴ = 0.0162, so g = 0.09 and h = 2, and χ²₂(q) = −2 ln(1 − q).
    assert spread_quantile(t([[0.3, 0.3, 0.0]]), 0.9).item() == pytest.approx(0.09 * -2 * math.log(0.1), rel=1e-5)
    # Equal σ: exactly σ²·χ²_k(q).
    assert spread_quantile(t([[0.1] * 4]), 0.9).item() == pytest.approx(0.01 * chi2_quantile(4, 0.9), rel=1e-5)
    assert spread_quantile(t([[0.2]]), 0.5).item() == pytest.approx(0.04 * chi2_quantile(1, 0.5), rel=1e-5)


def test_the_spread_distance_is_the_papers_squared_distance_and_ignores_sigma():
    actions, mean = t([[0.5, -0.2]]), t([[0.1, 0.1]])
    assert constraint_distance(actions, mean, "spread", t([[1e-5, 1e-5]])).item() == pytest.approx(0.16 + 0.09)
    # The actor's pull on a dimension β never varies is λ·2(π − μβ), not λ·2(π − μβ)/σβ² as with "standardized".
    policy_actions = actions.clone().requires_grad_(True)
    loss = actor_loss(t([[0.0]]), constraint_distance(policy_actions, mean, "spread", t([[1e-5, 1.0]])), t([[1.0]]))
    loss.backward()
    np.testing.assert_allclose(policy_actions.grad.numpy(), [[0.4, -0.3]], rtol=1e-5)  # 2·(π − μβ)·λ/(λ + 1)


def _silri(lagrange_update: str) -> SiLRI:
    return SiLRI(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        constraint="spread",
        lagrange_update=lagrange_update,
        seed=0,
        policy_kwargs=dict(lagrange_learning_rate=3e-4, lagrange_output_init="zero"),
    )


@pytest.mark.parametrize("lagrange_update", ["gradient", "dual_ascent"])
def test_lambda_rises_where_the_human_is_consistent_and_falls_where_he_is_not_at_the_same_distance(lagrange_update):
    # Two states, π(s) 0.3 from μβ(s) in both (distance 0.09): the human is consistent in the first (σβ = 0.1, bound
    # 0.01·χ²₁(0.9) = 0.027, violated) and not in the second (σβ = 0.5, bound 0.68, satisfied). The paper's
    # κσ̄β + c would give both the same sign of slack at this distance only by chance; here the sign follows σβ.
    model = _silri(lagrange_update)
    obs = t([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    std = t([[0.1], [0.5]])
    before = model.lagrange(obs).detach().squeeze(1)
    for _ in range(200):
        with th.no_grad():
            mean = model.actor(obs) + 0.3
        stats = model._lagrange_step(obs, mean, std)
    after = model.lagrange(obs).detach().squeeze(1)
    assert stats["violated_fraction"] == pytest.approx(0.5)
    assert after[0] > before[0] + 0.05 and after[1] < before[1] - 0.05
    assert stats["lambda_where_violated"] > stats["lambda_where_satisfied"]
