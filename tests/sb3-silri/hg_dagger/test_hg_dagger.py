"""HG-DAgger: its loss, what it trains, and that it learns FetchReach from 20 demonstrations."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from conftest import ScheduledCopilot, make_fetch_reach
from sb3_silri import HGDAgger
from sb3_silri.hg_dagger import behavior_cloning_loss
from silri_envs.episodes import record_episodes
from silri_envs.evaluation import success_rate
from silri_envs.experts import FetchReachExpert
from silri_envs.wrappers import InterventionWrapper


def test_behavior_cloning_loss():
    actions = th.tensor([[0.5, 0.0], [0.0, 0.0]])
    human = th.tensor([[0.0, 0.0], [0.0, 1.0]])
    assert behavior_cloning_loss(actions, human).item() == pytest.approx((0.25 + 1.0) / 2)


def test_only_the_actor_learns_and_only_from_d_i():
    env = InterventionWrapper(gym.make("Pendulum-v1", max_episode_steps=20), ScheduledCopilot({0, 1, 2}, np.ones(1)))
    model = HGDAgger("MlpPolicy", env, learning_starts=1000, seed=0)
    model.learn(40)
    model.set_logger(configure(None, []))
    # The actor is all HG-DAgger builds (tests/sb3-silri/test_class_tree.py); every one of its parameters must move.
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.train(5, 128)
    assert all(not th.equal(p, q) for p, q in zip(model.policy.parameters(), before, strict=True))
    assert {name.split(".")[0] for name in model.policy.state_dict()} == {"actor"}
    assert model.intervention_buffer.size() == 6 and model.logger.name_to_value["train/bc_loss"] > 0


@pytest.mark.slow
def test_hg_dagger_learns_fetch_reach_from_20_demonstrations():
    """
    Budget: 3,000 env steps and 3,000 behavior-cloning steps (about 15 s on 2 CPU cores). Seeds 0-4 of this
    setting all reached 1.00 (``benchmarks/results/learning_test_margins.json``): the bar 0.8 leaves a margin.
    """
    model = HGDAgger("MultiInputPolicy", make_fetch_reach(), learning_starts=0, seed=1)
    model.add_demonstrations(record_episodes(make_fetch_reach(), FetchReachExpert(gain=0.15), 20, seed=1))
    model.learn(3_000)
    assert success_rate(model, make_fetch_reach(), 30, seed=1_000) >= 0.8
