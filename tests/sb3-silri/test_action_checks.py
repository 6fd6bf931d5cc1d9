"""Nothing non-finite or mis-shaped reaches MuJoCo or an arm: the wrappers and the robot envs refuse it by name."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from conftest import ScheduledCopilot
from silri_envs.actions import checked_action
from silri_envs.wrappers import InterventionWrapper
from silri_envs.wrappers.workspace import WorkspaceClip


def test_checked_action_refuses_nan_inf_and_scalars_by_name():
    space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
    np.testing.assert_array_equal(checked_action([0.1, 0.2, 0.3, 0.4], space, "the policy"), np.float32([0.1, 0.2, 0.3, 0.4]))
    with pytest.raises(ValueError, match=r"from the copilot, \[nan, 0.0, 0.0, 0.0\], is not finite"):
        checked_action([np.nan, 0, 0, 0], space, "the copilot")
    with pytest.raises(ValueError, match="not finite"):
        checked_action([np.inf, 0, 0, 0], space, "the policy")
    with pytest.raises(ValueError, match=r"shape \(\), the env expects \(4,\).*not broadcast"):
        checked_action(0.5, space, "the copilot")


@pytest.mark.parametrize("bad", [np.array([np.nan, 0, 0, 0], dtype=np.float32), np.float32(0.3)])
def test_a_copilot_nan_or_scalar_never_reaches_mujoco(bad):
    env = InterventionWrapper(gym.make("FetchReach-v4"), ScheduledCopilot({1}, bad))
    env.reset(seed=0)
    before = env.unwrapped.data.qpos.copy()
    env.step(np.zeros(4, dtype=np.float32))  # step 0: the robot's, fine
    before = env.unwrapped.data.qpos.copy()
    with pytest.raises(ValueError, match="the copilot \\(ScheduledCopilot\\)"):
        env.step(np.zeros(4, dtype=np.float32))
    np.testing.assert_array_equal(env.unwrapped.data.qpos, before)  # the simulation did not move


def test_a_policy_nan_is_refused_by_the_intervention_wrapper_and_the_workspace_clip():
    env = InterventionWrapper(gym.make("FetchReach-v4"), ScheduledCopilot(set(), np.zeros(4)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="the policy"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0], dtype=np.float32))
    clip = WorkspaceClip(gym.make("FetchReach-v4"), low=[1.0, 0.4, 0.4], high=[1.6, 1.1, 0.9])
    clip.reset(seed=0)
    with pytest.raises(ValueError, match="not finite"):
        clip.step(np.array([np.nan, 0.0, 0.0, 0.0], dtype=np.float32))


class NaNEvery(gym.Wrapper):
    """Puts a NaN into the observation (or the reward) every ``period``-th step."""

    def __init__(self, env: gym.Env, period: int, where: str):
        super().__init__(env)
        self.period, self.where, self.t = period, where, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.t % self.period == 0:
            if self.where == "reward":
                reward = float("nan")
            else:
                obs = obs.copy()
                obs[0] = np.nan
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("where", ["observation", "reward"])
def test_a_nan_from_the_env_stops_learning_before_it_poisons_the_weights(where):
    from sb3_silri import HILSERL, SiLRI

    for algorithm in (SiLRI, HILSERL):
        model = algorithm("MlpPolicy", NaNEvery(gym.make("Pendulum-v1"), 10, where), learning_starts=5, seed=0)
        with pytest.raises(ValueError, match=f"non-finite {'reward' if where == 'reward' else repr(where)}"):
            model.learn(30)
        assert model.replay_buffer.size() == 9  # the NaN step was not stored
        weights = [p for p in model.policy.parameters()]
        assert all(th.isfinite(p).all() for p in weights)
