"""The paper's "space constraint": the commanded end-effector target never leaves an xyz box."""

from collections.abc import Callable, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from silri_envs.actions import checked_action
from silri_envs.mujoco_handles import fetch_env


def fetch_gripper_position(env: gym.Env) -> np.ndarray:
    """
    :param env: A gymnasium-robotics Fetch env (any wrapper around it)
    :return: The gripper's current xyz position (m)
    """
    base = fetch_env(env, "fetch_gripper_position")
    return base._utils.get_site_xpos(base.model, base.data, "robot0:grip").copy()


class WorkspaceClip(gym.ActionWrapper):
    """
    Clip end-effector position increments so that the commanded target ``position + scale · action[:3]``
    stays inside the box ``[low, high]``, and, for 6-DoF arms, rotation increments ``action[3:6]`` to
    ``rotation_limit``. Works for any arm whose action starts with xyz increments: the current position
    comes from ``get_position``.

    :param env: The arm env
    :param low: Lower corner of the box (m)
    :param high: Upper corner of the box (m)
    :param get_position: Returns the end effector's current xyz position
    :param translation_scale: Metres per unit of action (Fetch: 0.05)
    :param rotation_limit: Bound on each rotation increment (action units), or None when the action has none
    """

    def __init__(
        self,
        env: gym.Env,
        low: Sequence[float],
        high: Sequence[float],
        get_position: Callable[[gym.Env], np.ndarray] = fetch_gripper_position,
        translation_scale: float = 0.05,
        rotation_limit: float | None = None,
    ):
        super().__init__(env)
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        if self.low.shape != (3,) or self.high.shape != (3,) or np.any(self.low >= self.high):
            raise ValueError(f"the workspace box needs three lower bounds below three upper bounds, got {low} and {high}")
        self.get_position = get_position
        self.translation_scale = translation_scale
        self.rotation_limit = rotation_limit
        if not isinstance(env.action_space, spaces.Box):
            raise ValueError(f"the workspace box clips continuous actions, got a {type(env.action_space).__name__} space")
        self.action_box: spaces.Box = env.action_space
        if rotation_limit is not None and self.action_box.shape[0] < 6:
            raise ValueError("rotation_limit needs an action with rotation increments in dims 3:6")

    def action(self, action: np.ndarray) -> np.ndarray:
        action = checked_action(action, self.action_box, "the agent (policy or copilot)").astype(np.float64)
        position = self.get_position(self.env)
        target = np.clip(position + self.translation_scale * action[:3], self.low, self.high)
        # From outside the box (after a reset or a push) the way back may be longer than one action allows.
        action[:3] = np.clip((target - position) / self.translation_scale, -1.0, 1.0)
        if self.rotation_limit is not None:
            action[3:6] = np.clip(action[3:6], -self.rotation_limit, self.rotation_limit)
        return action.astype(self.action_box.dtype)

    def commanded_target(self, action: np.ndarray) -> np.ndarray:
        """
        :param action: A policy action
        :return: Where the clipped action sends the end effector
        """
        return self.get_position(self.env) + self.translation_scale * self.action(action)[:3]

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        return self.env.step(self.action(action))
