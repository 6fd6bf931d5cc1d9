"""ConRFT: Monte-Carlo returns, the calibrated CQL penalty and the BC + Q actor loss by hand; its two stages;
and that it learns FetchReach."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from conftest import ScheduledCopilot, train_with_unskilled_human
from sb3_silri import ConRFT
from sb3_silri.conrft import bc_q_actor_loss, calibrated_cql_penalty, monte_carlo_returns
from silri_envs.wrappers import InterventionWrapper


def test_monte_carlo_returns_by_hand():
    returns = monte_carlo_returns(np.array([-0.05, -0.05, 10.0]), np.array([0, 0, 1]), gamma=0.5)
    np.testing.assert_allclose(returns, [-0.05 + 0.5 * (-0.05 + 0.5 * 10), -0.05 + 0.5 * 10, 10.0], rtol=1e-6)


def test_calibrated_cql_penalty_by_hand():
    q_data = th.tensor([[1.0]])
    q_random = th.tensor([[0.0, 0.0]])
    q_policy = th.tensor([[-5.0]])
    # The policy action's value −5 is raised to the Monte-Carlo return 2 before the logsumexp.
    penalty = calibrated_cql_penalty(q_data, q_random, q_policy, th.tensor([[2.0]]), alpha=0.1)
    assert penalty.item() == pytest.approx(0.1 * (np.log(1 + 1 + np.exp(2.0)) - 1.0), rel=1e-6)
    # Without a known return (−inf) nothing is raised.
    uncalibrated = calibrated_cql_penalty(q_data, q_random, q_policy, th.tensor([[-np.inf]]), alpha=0.1)
    assert uncalibrated.item() == pytest.approx(0.1 * (np.log(2 + np.exp(-5.0)) - 1.0), rel=1e-6)


def test_bc_q_actor_loss_by_hand():
    q_values = th.tensor([[2.0], [4.0]])
    actions, stored = th.tensor([[0.5, 0.0], [0.0, 0.0]]), th.tensor([[0.0, 0.0], [0.0, 1.0]])
    # 0.5 * mean(0.25, 1.0) + 1.0 * mean(−2, −4)
    assert bc_q_actor_loss(q_values, actions, stored, 0.5, 1.0).item() == pytest.approx(0.3125 - 3.0)


def test_offline_stage_runs_once_on_demonstrations_then_online_td():
    env = InterventionWrapper(gym.make("Pendulum-v1", max_episode_steps=10), ScheduledCopilot({0, 1}, np.ones(1)))
    model = ConRFT("MlpPolicy", env, offline_steps=7, learning_starts=0, seed=0)
    rng = np.random.default_rng(0)
    observations = rng.uniform(-1, 1, size=(6, 3)).astype(np.float32)
    model.add_demonstration(observations, rng.uniform(-2, 2, size=(5, 1)), np.full(5, -1.0), np.zeros(5))
    np.testing.assert_allclose(model.mc_returns[:5], monte_carlo_returns(np.full(5, -1.0), np.zeros(5), model.gamma))
    offline_calls = []
    original = model.pretrain_offline
    model.pretrain_offline = lambda steps: offline_calls.append(steps) or original(steps)
    model.learn(20)
    assert offline_calls == [7]
    # The two online interventions of the first episode are in D_I with no Monte-Carlo bound.
    assert model.intervention_buffer.size() == 5 + 4 and np.all(np.isneginf(model.mc_returns[5:9]))
    model.set_logger(configure(None, []))
    model.train(1, 16)
    assert "train/critic_loss" in model.logger.name_to_value


@pytest.mark.slow
def test_conrft_learns_fetch_reach_with_the_unskilled_human():
    """
    1,000 offline steps, then 5,000 env steps (about 3 minutes on 2 CPU cores). With the defaults it shares with
    SiLRI (LayerNorm + SiLU networks, 2 critic steps per actor step, clip 40) this setting's seeds 0-2 reached
    0.83 / 0.93 / 0.87 (``benchmarks/results/learning_test_margins.json``; the earlier plain networks: 0.67 with
    seed 0), so the bar 0.5 leaves a wide margin; an untrained policy reaches 0.
    """
    assert train_with_unskilled_human(ConRFT, 5_000, seed=0, offline_steps=1_000) >= 0.5
