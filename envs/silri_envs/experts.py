"""Scripted experts for the gymnasium-robotics Fetch tasks and gym-hil's PandaPickCube: the noiseless core of the
simulated humans."""

from dataclasses import dataclass
from typing import Any

import numpy as np

#: Fetch actions move the end-effector target by action * 0.05 m.
FETCH_ACTION_SCALE = 0.05


def _towards(current: np.ndarray, target: np.ndarray, gain: float, step: float = FETCH_ACTION_SCALE) -> np.ndarray:
    return np.clip(gain * (target - current) / step, -1.0, 1.0)


class ScriptedExpert:
    """
    What a simulated human needs to know of an expert beyond its actions: the action bounds (env units), the
    gripper's open and close commands, and where the gripper is. Defaults are the Fetch tasks': motion and
    gripper in [-1, 1], +1 opens (this package's convention).
    """

    phases: tuple[str, ...] = ()
    gain: float
    action_low = np.array([-1.0, -1.0, -1.0, -1.0], dtype=np.float32)
    action_high = np.array([1.0, 1.0, 1.0, 1.0], dtype=np.float32)
    gripper_open = 1.0
    gripper_close = -1.0

    @staticmethod
    def gripper_position(obs: dict[str, Any]) -> np.ndarray:
        """
        :param obs: Observation
        :return: The gripper's position (m), where "the same place" of the SOP gate is measured
        """
        return obs["observation"][:3]


@dataclass(eq=False)
class FetchReachExpert(ScriptedExpert):
    """
    Moves the gripper straight to the goal; one phase ("reach") until within ``precision_radius``, then
    "align" (the precision phase, where a human hesitates).

    :param gain: Proportional gain (1 would command the whole remaining offset, clipped; the default takes
        about ten steps to a goal 10-15 cm away, the pace of a person on a device rather than a script's)
    :param precision_radius: Distance to the goal below which the motion counts as precise alignment (m)
    """

    phases = ("reach", "align")
    gain: float = 0.25
    precision_radius: float = 0.08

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


@dataclass(eq=False)
class FetchPushExpert(ScriptedExpert):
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
    gain: float = 1.0
    standoff: float = 0.06
    hover: float = 0.05
    push_speed: float = 0.6
    hold_radius: float = 0.02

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


@dataclass(eq=False)
class FetchPickAndPlaceExpert(ScriptedExpert):
    """
    Picks the block and carries it to the goal (which may be in the air). Phases: "approach" (above the
    block, fingers open), "descend" and "grasp" (precision), "transport" (coarse), "place" (precision,
    within ``place_radius`` of the goal).

    :param gain: Proportional gain of the position control
    :param hover: Height above the block for the approach (m)
    :param place_radius: Distance to the goal below which the motion counts as placing (m)
    """

    phases = ("approach", "descend", "grasp", "transport", "place")
    gain: float = 1.0
    hover: float = 0.05
    place_radius: float = 0.08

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


#: gym-hil's end-effector wrapper moves the mocap target by action * 0.025 m per step.
GYM_HIL_ACTION_SCALE = 0.025


@dataclass(eq=False)
class PandaPickCubeExpert(ScriptedExpert):
    """
    Lifts the cube of gym-hil's PandaPickCube (``gym_hil/PandaPickCube-v0``, state observations): above the cube
    with the fingers open, down to it, close while holding still, then up. Phases: "approach" and "lift" (coarse),
    "descend" and "grasp" (precision).

    The gripper is gym-hil's, in its units [0, 2]: in gym-hil 0.1.14 the command 2 closes the Robotiq 2F-85
    (measured: fingers 5.2 cm apart after five steps) and 0 opens it (13.5 cm), 1 holds; gym-hil's own gamepad
    wrapper labels 2 "open". The observation's ``agent_pos`` is joint positions (7), joint velocities (7), the
    gripper command (0-255) and the pinch point (3); ``environment_state`` is the cube's centre.

    :param gain: Proportional gain of the position control
    :param hover: Height above the cube's centre for the approach (m)
    :param lift_height: How far above the cube's start the lift aims (m; gym-hil's success is 10 cm)
    """

    phases = ("approach", "descend", "grasp", "lift")
    action_low = np.array([-1.0, -1.0, -1.0, 0.0], dtype=np.float32)
    action_high = np.array([1.0, 1.0, 1.0, 2.0], dtype=np.float32)
    gripper_open = 0.0
    gripper_close = 2.0
    #: Height of the cube's centre resting on the table (m): above it, a held cube has been lifted.
    cube_rest_height = 0.02
    gain: float = 1.0
    hover: float = 0.05
    lift_height: float = 0.15

    @staticmethod
    def gripper_position(obs: dict[str, Any]) -> np.ndarray:
        return obs["agent_pos"][15:18]

    def _parts(self, obs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, bool]:
        return self.gripper_position(obs), obs["environment_state"], float(obs["agent_pos"][14]) > 127.5

    def phase(self, obs: dict[str, Any]) -> str:
        pinch, cube, closing = self._parts(obs)
        offset = cube - pinch
        # The command is the only memory of a grasp in the observation: closed around the cube means holding it.
        if closing and np.linalg.norm(offset[:2]) < 0.02 and -0.005 < -offset[2] < 0.03:
            return "lift" if cube[2] > self.cube_rest_height + 0.01 else "grasp"
        if np.linalg.norm(offset) < 0.01:
            return "grasp"
        if np.linalg.norm(offset[:2]) > 0.01 or -offset[2] > self.hover + 0.02:
            return "approach"
        return "descend"

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        """
        :param obs: gym-hil state observation
        :return: The expert's action (dx, dy, dz, gripper) in gym-hil's units
        """
        pinch, cube, _ = self._parts(obs)
        phase = self.phase(obs)
        gripper = self.gripper_close if phase in ("grasp", "lift") else self.gripper_open
        if phase == "approach":
            target = cube + np.array([0.0, 0.0, self.hover])
        elif phase == "descend":
            target = cube
        elif phase == "grasp":
            # Rise slowly while the fingers close (about five steps): the cube follows once they hold it.
            target = pinch + np.array([0.0, 0.0, 0.004])
        else:
            target = cube + np.array([0.0, 0.0, self.lift_height])
        action = np.zeros(4, dtype=np.float32)
        action[:3] = _towards(pinch, target, self.gain, GYM_HIL_ACTION_SCALE)
        action[3] = gripper
        return action


EXPERTS: dict[str, type[ScriptedExpert]] = {
    "FetchReach": FetchReachExpert,
    "FetchPush": FetchPushExpert,
    "FetchPickAndPlace": FetchPickAndPlaceExpert,
    "PandaPickCube": PandaPickCubeExpert,
}
