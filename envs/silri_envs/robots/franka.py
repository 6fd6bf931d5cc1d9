"""A Franka arm as a Gymnasium env, through franky (PyPI ``franky-control``): the same code drives a real arm
and the libfranka-protocol simulator ``franky-sim``."""

import contextlib
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from silri_envs.actions import checked_action, gripper_closes
from silri_envs.robots.arm import CartesianArmEnv
from silri_envs.robots.geometry import compose_rotation, limit_rotation

#: franka_ros' "ready" pose: the gripper above the table, pointing down.
FRANKA_HOME_JOINTS = (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4)
#: A box in front of the robot (metres, base frame) that a Franka reaches pointing down; it holds the home pose
#: (TCP at about x 0.31, y 0, z 0.49).
FRANKA_WORKSPACE = ((0.25, -0.25, 0.10), (0.70, 0.25, 0.60))
GRIPPER_OPEN_WIDTH = 0.08


class FrankaEnv(CartesianArmEnv):
    """
    End-effector pose increments at a fixed control rate: ``action[:3]`` moves the TCP by up to
    ``translation_step`` metres per axis (base frame), ``action[3:6]`` rotates it by up to ``rotation_step``
    radians (a rotation vector, base frame), ``action[6] < 0`` closes the gripper and ``≥ 0``
    opens it (:data:`silri_envs.actions.GRIPPER_OPEN`: +1 opens, as on every env here).
    Every target is clipped to the workspace box (the paper's space constraint) and, when set, to
    ``rotation_limit`` radians from the home orientation. Motions are sent asynchronously and each step
    lasts one control period, so the arm moves smoothly while the policy computes the next action.

    After a reflex (collision, joint limit) the env recovers the robot's errors and ends the episode as
    truncated with ``info["reflex"] = True``; ``reset`` moves back to the home joints and opens the gripper.
    The reward is 0: tasks add theirs with a wrapper (a success classifier, a sparse reward).

    :param hostname: The robot's (or franky-sim's) address
    :param workspace: (low, high) corners of the TCP box, metres in the base frame
    :param home_joints: Joint positions that ``reset`` returns to (radians)
    :param control_hz: Control rate (paper: about 10 Hz)
    :param translation_step: Metres per unit of action per step
    :param rotation_step: Radians per unit of action per step
    :param rotation_limit: Largest rotation away from the home orientation (radians), or None
    :param cameras: Observation key → camera (anything ``open_camera`` accepts: a device index, a video
        file or stream URL, or an object with OpenCV's ``read()``)
    :param image_size: Height and width of the camera images (channel-first uint8)
    :param relative_dynamics_factor: franky's velocity/acceleration/jerk scaling (0, 1]
    :param realtime: Whether to require a realtime kernel (False for franky-sim or a non-RT computer)
    :param robot: A franky ``Robot`` to use instead of connecting to ``hostname``
    :param gripper: A franky ``Gripper`` to use instead of connecting to ``hostname``
    """

    def __init__(
        self,
        hostname: str = "127.0.0.1",
        workspace: tuple[Sequence[float], Sequence[float]] = FRANKA_WORKSPACE,
        home_joints: Sequence[float] = FRANKA_HOME_JOINTS,
        control_hz: float = 10.0,
        translation_step: float = 0.02,
        rotation_step: float = 0.1,
        rotation_limit: float | None = None,
        cameras: Mapping[str, Any] | None = None,
        image_size: int = 84,
        relative_dynamics_factor: float = 0.2,
        realtime: bool = False,
        robot: Any = None,
        gripper: Any = None,
    ):
        import franky

        self._franky = franky
        self._configure_arm(workspace, control_hz, translation_step, rotation_step, rotation_limit, cameras, image_size)
        self.home_joints = np.asarray(home_joints, dtype=np.float64)
        realtime_config = franky.RealtimeConfig.Enforce if realtime else franky.RealtimeConfig.Ignore
        self.robot = robot if robot is not None else franky.Robot(hostname, realtime_config=realtime_config)
        self.robot.relative_dynamics_factor = relative_dynamics_factor
        self.gripper = gripper if gripper is not None else franky.Gripper(hostname)
        self._open_cameras()
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        self.observation_space = self._observation_space(
            {
                "tcp_pose": gym.spaces.Box(-np.inf, np.inf, shape=(7,), dtype=np.float32),
                "joint_positions": gym.spaces.Box(-np.pi, np.pi, shape=(7,), dtype=np.float32),
                "gripper_width": gym.spaces.Box(0.0, GRIPPER_OPEN_WIDTH + 0.01, shape=(1,), dtype=np.float32),
            }
        )
        self._gripper_future: Any = None

    # ------------------------------------------------------------------ state

    def tcp_position(self) -> np.ndarray:
        """:return: The TCP's measured position (m, base frame)"""
        return np.asarray(self.robot.current_pose.end_effector_pose.translation, dtype=np.float64)

    def tcp_orientation(self) -> np.ndarray:
        """:return: The TCP's measured orientation, quaternion (x, y, z, w)"""
        return np.asarray(self.robot.current_pose.end_effector_pose.quaternion, dtype=np.float64)

    def _observation(self) -> dict[str, np.ndarray]:
        width = float(np.clip(self.gripper.width, 0.0, GRIPPER_OPEN_WIDTH + 0.01))
        obs = {
            "tcp_pose": np.concatenate([self.tcp_position(), self.tcp_orientation()]).astype(np.float32),
            "joint_positions": np.asarray(self.robot.current_joint_positions, dtype=np.float32),
            "gripper_width": np.array([width], dtype=np.float32),
        }
        return self._with_camera_frames(obs)

    # ------------------------------------------------------------------ control

    def clipped_target(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        :param action: A policy action in [-1, 1]^7
        :return: The TCP target position (inside the box) and orientation (within the rotation limit)
        """
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        position = np.clip(self.tcp_position() + self.translation_step * action[:3], self.low, self.high)
        orientation = compose_rotation(self.tcp_orientation(), self.rotation_step * action[3:6])
        if self.rotation_limit is not None and self._home_orientation is not None:
            orientation = limit_rotation(orientation, self._home_orientation, self.rotation_limit)
        return position, orientation

    def _recover(self) -> bool:
        """:return: Whether the robot had to be recovered from a reflex"""
        if not self.robot.has_errors:
            return False
        self.robot.recover_from_errors()
        return True

    def _command_gripper(self, close: bool) -> None:
        # The gripper runs one command at a time (a new one sent while one runs blocks until the server gives
        # up), so a change of command waits, step by step, until the running one has finished.
        if close == self._gripper_closed:
            return
        if self._gripper_future is not None and not self._gripper_future.wait(0.0):
            return
        if close:
            self._gripper_future = self.gripper.grasp_async(0.0, 0.05, 20.0, epsilon_outer=GRIPPER_OPEN_WIDTH)
        else:
            self._gripper_future = self.gripper.open_async(0.05)
        self._gripper_closed = close

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """
        One control period: send the clipped target, wait for the period's end, observe.

        :param action: A policy action in [-1, 1]^7
        :return: Observation, reward 0, never terminated, truncated after a reflex, and the info
            (``tcp_target``, ``reflex``)
        """
        # Nothing non-finite or mis-shaped is ever sent to the arm.
        action = checked_action(action, self.action_space, "the agent (policy or copilot)")
        franky = self._franky
        position, orientation = self.clipped_target(action)
        info: dict[str, Any] = {"tcp_target": position, "reflex": False}
        try:
            motion = franky.CartesianMotion(franky.Affine(position, orientation), franky.ReferenceType.Absolute)
            self.robot.move(motion, asynchronous=True)
        except franky.ControlException as error:
            info.update(reflex=True, error=str(error))
        self._command_gripper(gripper_closes(action[6]))
        self._wait_for_tick()
        if self._recover():
            info["reflex"] = True
        return self._observation(), 0.0, False, bool(info["reflex"]), info

    def _move_home(self) -> None:
        franky = self._franky
        self._recover()
        self.robot.join_motion()
        self.robot.move(franky.JointMotion(self.home_joints.tolist()))
        if self._gripper_future is not None:
            self._gripper_future.wait()
        self.gripper.open(0.05)
        self._gripper_closed, self._gripper_future = False, None
        self._home_orientation = self.tcp_orientation()

    def close(self) -> None:
        self._release_cameras()
        with contextlib.suppress(self._franky.ControlException):
            self.robot.join_motion()
        if self._gripper_future is not None:
            # franky's future of a gripper command still running crashes the process when it is destroyed.
            self._gripper_future.wait()
            self._gripper_future = None
