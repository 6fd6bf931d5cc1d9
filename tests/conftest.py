import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import silri_envs  # noqa: F401  (registers the Fetch ids)
from silri_envs.copilots import Copilot

# Two cores: one torch thread per test process keeps timings steady and leaves a core for MuJoCo.
th.set_num_threads(1)


class ScheduledCopilot(Copilot):
    """Takes over on the steps of each episode listed in ``steps`` with a fixed, recognisable action."""

    def __init__(self, steps: set[int], action: np.ndarray):
        self.steps = steps
        self.action = np.asarray(action, dtype=np.float32)
        self.t = 0

    def reset(self, observation, info, seed=None) -> None:
        self.t = 0

    def act(self, observation, policy_action):
        step, self.t = self.t, self.t + 1
        return self.action.copy() if step in self.steps else None


@pytest.fixture
def scheduled_copilot():
    return ScheduledCopilot


def make_fetch_reach(max_episode_steps: int | None = None) -> gym.Env:
    from silri_envs.wrappers import SparseRewardWrapper

    kwargs = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    return SparseRewardWrapper(gym.make("FetchReach-v4", **kwargs))
