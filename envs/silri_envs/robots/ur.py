"""A Universal Robots arm as a Gymnasium env, through ur_rtde (PyPI ``ur-rtde``): servoL or speedL at the
control rate, with the same action, observation and workspace clip as :class:`~silri_envs.robots.franka.FrankaEnv`.

Not yet run on a real UR arm (no UR simulator is available to the project's CI); everything above the
ur_rtde calls is tested.
"""

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from silri_envs.actions import checked_action, gripper_closes
from silri_envs.robots.arm import CartesianArmEnv
from silri_envs.robots.geometry import (
    compose_rotation,
    limit_rotation,
    quaternion_to_rotation_vector,
    rotation_vector_to_quaternion,
)

#: A common UR "home": the tool above the table, pointing down (radians).
UR_HOME_JOINTS = (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0)
UR_WORKSPACE = ((-0.30, -0.60, 0.05), (0.30, -0.20, 0.50))
#: ur_rtde's safety mode value for "normal"; anything else (protective stop, ...) ends the episode.
SAFETY_NORMAL = 1
CONTROL_MODES = ("servo", "speed")


class UREnv(CartesianArmEnv):
    """
    End-effector pose increments for a UR arm: ``action[:3]`` moves the TCP by up to ``translation_step``
    metres per axis (base frame), ``action[3:6]`` rotates it by up to ``rotation_step`` radians,
    ``action[6] < 0`` closes the gripper (a tool digital output) and ``≥ 0`` opens it (+1 opens, as everywhere).
    Targets are clipped to the workspace box
    and, when set, to ``rotation_limit`` from the home orientation. ``control_mode="servo"`` streams
    ``servoL`` targets; ``"speed"`` streams ``speedL`` velocities that reach the target in one period.

    A protective or safety stop ends the episode as truncated with ``info["reflex"] = True``; the arm is
    stopped and ``reset`` unlocks the protective stop (through the dashboard client, when given) and
    moves back home.

    :param hostname: The robot's address
    :param workspace: (low, high) corners of the TCP box (m, base frame)
    :param home_joints: Joint positions of ``reset`` (radians)
    :param control_hz: Control rate
    :param control_mode: "servo" (servoL) or "speed" (speedL)
    :param translation_step: Metres per unit of action per step
    :param rotation_step: Radians per unit of action per step
    :param rotation_limit: Largest rotation from the home orientation (radians), or None
    :param gripper_output: Tool digital output that closes the gripper
    :param cameras: Observation key → camera source (see ``open_camera``)
    :param image_size: Height and width of the camera images
    :param control: An ``rtde_control.RTDEControlInterface`` (connected to ``hostname`` when None)
    :param receive: An ``rtde_receive.RTDEReceiveInterface``
    :param io: An ``rtde_io.RTDEIOInterface``
    :param dashboard: A ``dashboard_client.DashboardClient``, to unlock protective stops (optional)
    """

    def __init__(
        self,
        hostname: str = "192.168.1.102",
        workspace: tuple[Sequence[float], Sequence[float]] = UR_WORKSPACE,
        home_joints: Sequence[float] = UR_HOME_JOINTS,
        control_hz: float = 10.0,
        control_mode: str = "servo",
        translation_step: float = 0.02,
        rotation_step: float = 0.1,
        rotation_limit: float | None = None,
        gripper_output: int = 0,
        cameras: Mapping[str, Any] | None = None,
        image_size: int = 84,
        control: Any = None,
        receive: Any = None,
        io: Any = None,
        dashboard: Any = None,
    ):
        if control_mode not in CONTROL_MODES:
            raise ValueError(f"control_mode must be one of {CONTROL_MODES}, got {control_mode!r}")
        self._configure_arm(workspace, control_hz, translation_step, rotation_step, rotation_limit, cameras, image_size)
        if control is None or receive is None or io is None:
            import rtde_control
            import rtde_io
            import rtde_receive

            control = control or rtde_control.RTDEControlInterface(hostname)
            receive = receive or rtde_receive.RTDEReceiveInterface(hostname)
            io = io or rtde_io.RTDEIOInterface(hostname)
        self.control, self.receive, self.io, self.dashboard = control, receive, io, dashboard
        self.home_joints = [float(q) for q in home_joints]
        self.control_mode = control_mode
        self.gripper_output = gripper_output
        self._open_cameras()
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        self.observation_space = self._observation_space(
            {
                "tcp_pose": gym.spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32),
                "joint_positions": gym.spaces.Box(-2 * np.pi, 2 * np.pi, shape=(6,), dtype=np.float32),
                "gripper_closed": gym.spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32),
            }
        )

    def tcp_pose(self) -> np.ndarray:
        """:return: The measured TCP pose: position (m) and rotation vector (rad), base frame"""
        return np.asarray(self.receive.getActualTCPPose(), dtype=np.float64)

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {
            "tcp_pose": self.tcp_pose().astype(np.float32),
            "joint_positions": np.asarray(self.receive.getActualQ(), dtype=np.float32),
            "gripper_closed": np.array([float(self._gripper_closed)], dtype=np.float32),
        }
        return self._with_camera_frames(obs)

    def clipped_target(self, action: np.ndarray) -> np.ndarray:
        """
        :param action: A policy action in [-1, 1]^7
        :return: The TCP target pose [x, y, z, rx, ry, rz], position inside the box
        """
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        pose = self.tcp_pose()
        position = np.clip(pose[:3] + self.translation_step * action[:3], self.low, self.high)
        orientation = compose_rotation(rotation_vector_to_quaternion(pose[3:]), self.rotation_step * action[3:6])
        if self.rotation_limit is not None and self._home_orientation is not None:
            orientation = limit_rotation(orientation, self._home_orientation, self.rotation_limit)
        return np.concatenate([position, quaternion_to_rotation_vector(orientation)])

    def _safe(self) -> bool:
        return int(self.receive.getSafetyMode()) == SAFETY_NORMAL

    def hold(self) -> None:
        """Stop streaming and keep the current pose (the learner is gone, or the episode was cut)."""
        if self.control_mode == "servo":
            self.control.servoStop()
        else:
            self.control.speedStop()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """
        One control period: send the clipped target, wait for the period's end, observe.

        :param action: A policy action in [-1, 1]^7
        :return: Observation, reward 0, never terminated, truncated at a protective or safety stop, and the info
            (``tcp_target``, ``reflex``)
        """
        # Nothing non-finite or mis-shaped is ever sent to the arm.
        action = checked_action(action, self.action_space, "the agent (policy or copilot)")
        info: dict[str, Any] = {"reflex": False}
        if not self._safe():
            self.hold()
            info["reflex"] = True
            return self._observation(), 0.0, False, True, info
        target = self.clipped_target(action)
        info["tcp_target"] = target[:3]
        if self.control_mode == "servo":
            # velocity and acceleration are unused by servoL; lookahead 0.1 s and gain 300 are ur_rtde's defaults
            self.control.servoL(target.tolist(), 0.5, 0.5, self.period, 0.1, 300)
        else:
            velocity = np.concatenate([(target[:3] - self.tcp_pose()[:3]) / self.period, np.zeros(3)])
            self.control.speedL(velocity.tolist(), 0.5, self.period)
        close = gripper_closes(action[6])
        if close != self._gripper_closed:
            self.io.setToolDigitalOut(self.gripper_output, close)
            self._gripper_closed = close
        self._wait_for_tick()
        if not self._safe():
            self.hold()
            info["reflex"] = True
        return self._observation(), 0.0, False, bool(info["reflex"]), info

    def _move_home(self) -> None:
        self.hold()
        if not self._safe():
            if self.dashboard is None:
                raise RuntimeError("the UR arm is in a protective stop: clear it on the pendant or pass a dashboard client")
            self.dashboard.unlockProtectiveStop()
        self.control.moveJ(self.home_joints, 0.5, 0.5)
        self.io.setToolDigitalOut(self.gripper_output, False)
        self._gripper_closed = False
        self._home_orientation = rotation_vector_to_quaternion(self.tcp_pose()[3:])

    def close(self) -> None:
        self._release_cameras()
        self.hold()
        self.control.disconnect()
