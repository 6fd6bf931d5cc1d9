"""Scripted experts for the gymnasium-robotics Fetch tasks: the noiseless core of the simulated humans."""

from typing import Any

import numpy as np

#: Fetch actions move the end-effector target by action * 0.05 m.
FETCH_ACTION_SCALE = 0.05


def _towards(current: np.ndarray, target: np.ndarray, gain: float) -> np.ndarray:
    return np.clip(gain * (target - current) / FETCH_ACTION_SCALE, -1.0, 1.0)


class FetchReachExpert:
    """
    Moves the gripper straight to the goal; one phase ("reach") until within ``precision_radius``, then
    "align" (the precision phase, where a human hesitates).

    :param gain: Proportional gain (1 means: command the whole remaining offset, clipped)
    :param precision_radius: Distance to the goal below which the motion counts as precise alignment (m)
    """

    phases = ("reach", "align")

    def __init__(self, gain: float = 1.0, precision_radius: float = 0.03):
        self.gain = gain
        self.precision_radius = precision_radius

    def phase(self, obs: dict[str, Any]) -> str:
        """
        :param obs: Fetch observation dict
        :return: The name of the task phase the expert is in
        """
        distance = np.linalg.norm(obs["desired_goal"] - obs["observation"][:3])
        return "align" if distance < self.precision_radius else "reach"

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        """
        :param obs: Fetch observation dict
        :return: The expert's action (dx, dy, dz, gripper) in env units
        """
        action = np.zeros(4, dtype=np.float32)
        action[:3] = _towards(obs["observation"][:3], obs["desired_goal"], self.gain)
        return action
