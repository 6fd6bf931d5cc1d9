"""Which parameters each learner step may and may not move, and what λ and β learn on synthetic data."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_silri import SiLRI
from sb3_silri.silri.constraints import ConstantLagrange
from sb3_silri.silri.losses import lagrange_loss


def _snapshot(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _changed(module: th.nn.Module, before: list[th.Tensor]) -> bool:
    return any(not th.equal(p, q) for p, q in zip(module.parameters(), before, strict=True))


@pytest.fixture
def fitted_model():
    model = SiLRI(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        batch_size=32,
        intervention_batch_size=32,
        behavior_kwargs=dict(pretrain_steps=5),
        seed=0,
    )
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(41, 3)).astype(np.float32)
    model.add_demonstration(obs, rng.uniform(-2, 2, size=(40, 1)), np.full(40, -0.05), np.zeros(40, dtype=bool))
    model.train(0, 32)  # runs β's (shortened) pre-training, no learner step
    assert model.n_behavior_updates == 5
    model.learn(64)  # fills D_R (learning_starts=100, so no update yet)
    return model


def _networks(model: SiLRI) -> dict[str, th.nn.Module]:
    return {
        "actor": model.actor,
        "critic": model.critic,
        "behavior": model.behavior,
        "lagrange": model.lagrange,
        "actor_target": model.actor_target,
        "critic_target": model.critic_target,
    }


def _moved_by(model: SiLRI, step) -> set[str]:
    before = {name: _snapshot(net) for name, net in _networks(model).items()}
    step()
    return {name for name, net in _networks(model).items() if _changed(net, before[name])}


def test_actor_step_moves_only_the_actor(fitted_model):
    data = fitted_model._sample_learner_batch(32)
    mean, _, lagrange, _ = fitted_model._imitation_targets(data.observations)
    assert _moved_by(fitted_model, lambda: fitted_model._actor_step(data.observations, mean, lagrange)) == {"actor"}


def test_lagrange_step_moves_only_lambda(fitted_model):
    data = fitted_model._sample_learner_batch(32)
    mean, std, _, _ = fitted_model._imitation_targets(data.observations)
    assert _moved_by(fitted_model, lambda: fitted_model._lagrange_step(data.observations, mean, std)) == {"lagrange"}


def test_behavior_step_moves_only_beta(fitted_model):
    assert _moved_by(fitted_model, lambda: fitted_model.train_behavior(3)) == {"behavior"}


def test_critic_step_moves_only_the_critic_and_as_released_the_targets(fitted_model):
    data = fitted_model._sample_learner_batch(32)
    # The released schedule (the default) Polyak-averages both targets after every critic step.
    assert _moved_by(fitted_model, lambda: fitted_model._critic_step(data)) == {"critic", "actor_target", "critic_target"}
    fitted_model.target_update = "learner_step"  # Algorithm 1's order: targets only at the end of the learner step
    assert _moved_by(fitted_model, lambda: fitted_model._critic_step(data)) == {"critic"}
    fitted_model.target_update = "critic_step"


def test_full_learner_step_moves_targets_but_not_beta(fitted_model):
    moved = _moved_by(fitted_model, lambda: fitted_model.train(1, 32))
    assert moved == {"actor", "critic", "lagrange", "actor_target", "critic_target"}


def test_constant_lambda_never_trains_the_lagrange_network(fitted_model):
    fitted_model.lagrange_update = ConstantLagrange(1)  # an int, as a YAML file may give it
    moved = _moved_by(fitted_model, lambda: fitted_model.train(2, 32))
    assert "lagrange" not in moved
    assert fitted_model.logger.name_to_value["train/lambda_mean"] == pytest.approx(1.0)


def test_lambda_is_nonnegative_rises_where_violated_and_falls_where_satisfied():
    model = SiLRI(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        policy_kwargs=dict(lagrange_learning_rate=1e-3, lagrange_output_init="zero"),  # every state starts at ln 2
        seed=0,
    )
    violated_states = th.tensor([[-0.9, 0.0, 0.0]]).repeat(64, 1) + 0.05 * th.randn(64, 3)
    satisfied_states = th.tensor([[0.9, 0.0, 0.0]]).repeat(64, 1) + 0.05 * th.randn(64, 3)
    states = th.cat([violated_states, satisfied_states])
    # ‖π-μβ‖² = 1 against a tolerance κσ̄β + c = 0.2 in one region, 0.01 against 0.2 in the other.
    distance = th.cat([th.ones(64, 1), th.full((64, 1), 0.01)])
    std_mean = th.full((128, 1), 0.1)
    with th.no_grad():
        start = model.lagrange(states)
    assert th.allclose(start, th.full_like(start, np.log(2.0)))
    for _ in range(300):
        loss = lagrange_loss(model.lagrange(states), distance - 1.0 * std_mean - 0.1)
        model.lagrange.optimizer.zero_grad()
        loss.backward()
        model.lagrange.optimizer.step()
    with th.no_grad():
        end = model.lagrange(states)
        far_probe = model.lagrange(th.randn(1000, 3) * 10)
    assert (end >= 0).all() and (far_probe >= 0).all()
    assert end[:64].mean() > start[:64].mean() + 0.3
    assert end[64:].mean() < start[64:].mean() - 0.3


@pytest.mark.slow
def test_beta_learns_a_state_dependent_std():
    """Consistent human in one region (s₀ < 0), noisy human in the other (s₀ > 0)."""
    model = SiLRI("MlpPolicy", gym.make("Pendulum-v1"), intervention_batch_size=128, seed=0)
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(1)
    for region, action_std in ((-1, 0.02), (1, 0.8)):
        for _ in range(10):
            obs = np.zeros((41, 3), dtype=np.float32)
            obs[:, 0] = region * rng.uniform(0.3, 1.0, size=41)
            obs[:, 1] = rng.uniform(-1, 1, size=41)
            actions = np.clip(0.5 + action_std * rng.standard_normal((40, 1)), -2, 2)
            model.add_demonstration(obs, actions, np.zeros(40), np.zeros(40, dtype=bool))
    model.train_behavior(1500)
    probe = th.zeros(200, 3)
    probe[:, 0] = th.linspace(0.4, 0.9, 100).repeat(2) * th.cat([-th.ones(100), th.ones(100)])
    with th.no_grad():
        mean, std = model.behavior(probe)
    consistent, noisy = std[:100].mean().item(), std[100:].mean().item()
    # Pendulum's actions span [-2, 2]: normalised stds are 0.01 and 0.4.
    assert noisy > 5 * consistent
    assert noisy == pytest.approx(0.4, rel=0.35)
    assert mean[:100].mean().item() == pytest.approx(0.25, abs=0.05)
