"""The paper's robustness study: the object is moved once, mid-episode, by someone other than the robot."""

from typing import Any, SupportsFloat

import gymnasium as gym
import mujoco
import numpy as np

from silri_envs.mujoco_handles import fetch_env


class ObjectDisturbance(gym.Wrapper):
    """
    Once per episode, at a step drawn from ``step_range``, displace the Fetch block horizontally by a
    distance drawn from ``distance_range`` (FetchReach has no block: its goal moves instead). The step's
    info carries ``disturbed: True``.

    :param env: A gymnasium-robotics Fetch env
    :param step_range: Inclusive range of the step at which the disturbance happens
    :param distance_range: Range of the horizontal displacement (m)
    :param seed: Seed of the disturbance's randomness
    """

    def __init__(
        self,
        env: gym.Env,
        step_range: tuple[int, int] = (10, 25),
        distance_range: tuple[float, float] = (0.05, 0.10),
        seed: int | None = None,
    ):
        super().__init__(env)
        self.step_range = step_range
        self.distance_range = distance_range
        self.rng = np.random.default_rng(seed)
        self._disturb_at = -1
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self._t = 0
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._disturb_at = int(self.rng.integers(self.step_range[0], self.step_range[1] + 1))
        return self.env.reset(seed=seed, options=options)

    def _displacement(self) -> np.ndarray:
        angle = self.rng.uniform(0, 2 * np.pi)
        return self.rng.uniform(*self.distance_range) * np.array([np.cos(angle), np.sin(angle)])

    def _disturb(self) -> None:
        base = fetch_env(self.env, "ObjectDisturbance")
        if getattr(base, "has_object", False):
            qpos = base._utils.get_joint_qpos(base.model, base.data, "object0:joint").copy()
            qpos[:2] += self._displacement()
            base._utils.set_joint_qpos(base.model, base.data, "object0:joint", qpos)
            qvel = np.zeros(6)
            base._utils.set_joint_qvel(base.model, base.data, "object0:joint", qvel)
            mujoco.mj_forward(base.model, base.data)
        else:
            base.goal = base.goal.copy()
            base.goal[:2] += self._displacement()

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        disturbed = self._t == self._disturb_at
        if disturbed:
            self._disturb()
        self._t += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "disturbed": disturbed}
