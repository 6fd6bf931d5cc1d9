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

    :param gain: Proportional gain (1 would command the whole remaining offset, clipped; the default takes
        about ten steps to a goal 10-15 cm away, the pace of a person on a device rather than a script's)
    :param precision_radius: Distance to the goal below which the motion counts as precise alignment (m)
    """

    phases = ("reach", "align")

    def __init__(self, gain: float = 0.25, precision_radius: float = 0.08):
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


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(vector)
    return vector / norm if norm > 1e-8 else np.zeros_like(vector)


class FetchPushExpert:
    """
    Pushes the block to the goal with closed fingers: approach a point behind the block above the table,
    descend, then push along the block-to-goal line, re-approaching whenever the block has slid sideways.
    Phases: "approach" and "descend" (coarse), "push" (contact, the precision phase).

    :param gain: Proportional gain of the position control
    :param standoff: Distance behind the block's centre where the push starts (m)
    :param hover: Height above the block for the approach (m)
    :param push_speed: Largest action while in contact (slower pushes overshoot less)
    :param hold_radius: Block-to-goal distance under which the fingers stop and hold (m)
    """

    phases = ("approach", "descend", "push")

    def __init__(
        self,
        gain: float = 1.0,
        standoff: float = 0.06,
        hover: float = 0.05,
        push_speed: float = 0.6,
        hold_radius: float = 0.02,
    ):
        self.gain = gain
        self.standoff = standoff
        self.hover = hover
        self.push_speed = push_speed
        self.hold_radius = hold_radius

    def _geometry(self, obs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        grip, block, goal = obs["observation"][:3], obs["observation"][3:6], obs["desired_goal"]
        direction = _unit(np.array([*(goal - block)[:2], 0.0]))
        return grip, block, goal, direction

    def phase(self, obs: dict[str, Any]) -> str:
        grip, block, _, direction = self._geometry(obs)
        start = block - self.standoff * direction
        offset = grip - block
        along = float(offset @ direction)
        lateral = np.linalg.norm(offset[:2] - along * direction[:2])
        if along < 0.0 and lateral < 0.03 and abs(grip[2] - block[2]) < 0.015:
            return "push"
        if np.linalg.norm((block - obs["desired_goal"])[:2]) < self.hold_radius:
            return "push"
        if np.linalg.norm((grip - start)[:2]) < 0.015:
            return "descend"
        return "approach"

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        grip, block, goal, direction = self._geometry(obs)
        phase = self.phase(obs)
        start = block - self.standoff * direction
        if phase == "approach":
            # Stay high while moving around the block, so as not to knock it.
            target = start + np.array([0.0, 0.0, self.hover])
            if np.linalg.norm((grip - start)[:2]) > 0.03 and grip[2] < block[2] + self.hover - 0.01:
                target = np.array([grip[0], grip[1], block[2] + self.hover])  # lift first, then travel
        elif phase == "descend":
            target = start
        else:
            # The block moves with the fingers: move them by what the block still has to travel.
            remaining = goal - block
            remaining[2] = 0.0
            if np.linalg.norm(remaining[:2]) < self.hold_radius:
                remaining[:] = 0.0
            target = grip + remaining
            target[2] = block[2]
        action = np.full(4, -1.0, dtype=np.float32)
        action[:3] = _towards(grip, target, self.gain)
        if phase == "push":
            action[:3] = np.clip(action[:3], -self.push_speed, self.push_speed)
        return action


class FetchPickAndPlaceExpert:
    """
    Picks the block and carries it to the goal (which may be in the air). Phases: "approach" (above the
    block, fingers open), "descend" and "grasp" (precision), "transport" (coarse), "place" (precision,
    within ``place_radius`` of the goal).

    :param gain: Proportional gain of the position control
    :param hover: Height above the block for the approach (m)
    :param place_radius: Distance to the goal below which the motion counts as placing (m)
    """

    phases = ("approach", "descend", "grasp", "transport", "place")

    def __init__(self, gain: float = 1.0, hover: float = 0.05, place_radius: float = 0.08):
        self.gain = gain
        self.hover = hover
        self.place_radius = place_radius

    @staticmethod
    def _parts(obs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        observation = obs["observation"]
        return observation[:3], observation[3:6], obs["desired_goal"], float(observation[9] + observation[10])

    def phase(self, obs: dict[str, Any]) -> str:
        grip, block, goal, finger_width = self._parts(obs)
        offset = block - grip
        held = np.linalg.norm(offset) < 0.02 and finger_width < 0.06
        if held:
            return "place" if np.linalg.norm(goal - block) < self.place_radius else "transport"
        # Once the fingers close around the block, keep closing: a person does not let go to re-align.
        closing = np.linalg.norm(offset) < 0.03 and finger_width < 0.08
        if closing or np.linalg.norm(offset) < 0.012:
            return "grasp"
        if np.linalg.norm(offset[:2]) > 0.01:
            return "approach"
        return "descend"

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        grip, block, goal, _ = self._parts(obs)
        phase = self.phase(obs)
        action = np.zeros(4, dtype=np.float32)
        if phase == "approach":
            target = block + np.array([0.0, 0.0, self.hover])
            target[2] = max(target[2], grip[2]) if np.linalg.norm((block - grip)[:2]) > 0.03 else target[2]
            action[3] = 1.0
        elif phase == "descend":
            target, action[3] = block, 1.0
        elif phase == "grasp":
            target, action[3] = block, -1.0
        else:
            target, action[3] = goal, -1.0
        action[:3] = _towards(grip, target, self.gain)
        return action


EXPERTS = {"FetchReach": FetchReachExpert, "FetchPush": FetchPushExpert, "FetchPickAndPlace": FetchPickAndPlaceExpert}
