"""What the Franka and UR envs share: the TCP workspace box, Cartesian steps per action, a control period kept by
the clock, and the cameras."""

import time
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from silri_envs.robots.cameras import Camera, open_camera


class CartesianArmEnv(gym.Env):
    """
    The base of :class:`~silri_envs.robots.franka.FrankaEnv` and :class:`~silri_envs.robots.ur.UREnv`: each
    subclass calls :meth:`_configure_arm` first in its ``__init__`` (before connecting, so that bad settings refuse
    without touching the arm), then builds its observation space with :meth:`_observation_space`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def _configure_arm(
        self,
        workspace: tuple[Sequence[float], Sequence[float]],
        control_hz: float,
        translation_step: float,
        rotation_step: float,
        rotation_limit: float | None,
        cameras: Mapping[str, Any] | None,
        image_size: int,
    ) -> None:
        """
        :param workspace: (low, high) corners of the TCP box (m, base frame)
        :param control_hz: Control rate
        :param translation_step: Metres per unit of action per step
        :param rotation_step: Radians per unit of action per step
        :param rotation_limit: Largest rotation from the home orientation (radians), or None
        :param cameras: Observation key → camera source (see ``open_camera``)
        :param image_size: Height and width of the camera images
        :raises ValueError: For a workspace that is not a box, or a rate that is not positive
        """
        self.low, self.high = (np.asarray(corner, dtype=np.float64) for corner in workspace)
        if self.low.shape != (3,) or self.high.shape != (3,) or np.any(self.low >= self.high):
            raise ValueError(f"the workspace box needs three lower bounds below three upper bounds, got {workspace}")
        if control_hz <= 0:
            raise ValueError(f"control_hz must be positive, got {control_hz}")
        self.period = 1.0 / control_hz
        self.translation_step = translation_step
        self.rotation_step = rotation_step
        self.rotation_limit = rotation_limit
        self.image_size = image_size
        self._camera_sources = dict(cameras or {})
        self.cameras: dict[str, Camera] = {}
        self._home_orientation: np.ndarray | None = None
        self._gripper_closed = False
        self._next_tick = 0.0

    def _open_cameras(self) -> None:
        self.cameras = {key: open_camera(source, self.image_size) for key, source in self._camera_sources.items()}

    def _observation_space(self, state: dict[str, gym.spaces.Space]) -> gym.spaces.Dict:
        """:return: ``state``'s keys and one channel-first uint8 image key per camera"""
        shape = (3, self.image_size, self.image_size)
        images = {key: gym.spaces.Box(0, 255, shape=shape, dtype=np.uint8) for key in self._camera_sources}
        return gym.spaces.Dict({**state, **images})

    def _with_camera_frames(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        for key, camera in self.cameras.items():
            obs[key] = camera.read()
        return obs

    def _wait_for_tick(self) -> None:
        delay = self._next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        # A late step does not shorten the next one: the schedule restarts from now.
        self._next_tick = max(self._next_tick + self.period, time.monotonic())

    def _observation(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _move_home(self) -> None:
        """Bring the arm to its home pose with the gripper open, and set :attr:`_home_orientation`."""
        raise NotImplementedError

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """
        :param seed: Seeds the env's random generator (the arm itself has none)
        :param options: Unused
        :return: The observation at the home pose, and an empty info
        """
        super().reset(seed=seed)
        self._move_home()
        self._next_tick = time.monotonic() + self.period
        return self._observation(), {}

    def _release_cameras(self) -> None:
        for camera in self.cameras.values():
            camera.release()
