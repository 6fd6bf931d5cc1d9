"""Camera observations for MuJoCo tasks, so that image policies see what the paper's arms see."""

import atexit
import weakref
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from silri_envs.mujoco_handles import mujoco_env

CameraSpec = str | dict[str, Any]

#: Fetch cameras: a view of the table from the robot's side, a little above and behind the gripper's
#: workspace, and the camera in the gripper. A dict is a free camera (MuJoCo's lookat, distance, azimuth
#: and elevation); a string names a camera of the model.
FETCH_CAMERAS: dict[str, CameraSpec] = {
    "side_image": {"lookat": (1.3, 0.75, 0.42), "distance": 1.0, "azimuth": 90.0, "elevation": -45.0},
    "wrist_image": "gripper_camera_rgb",
}
#: The success classifier's camera: a close oblique view of the table from the robot's left, in which the
#: block and the goal marker stay visible beside the gripper (from straight above, the gripper hides them
#: whenever it is near the block, which is when success is decided).
FETCH_TABLE_CAMERA: CameraSpec = {"lookat": (1.3, 0.75, 0.42), "distance": 0.8, "azimuth": 90.0, "elevation": -55.0}


_OPEN_RENDERERS: "weakref.WeakSet[mujoco.Renderer]" = weakref.WeakSet()
_EXIT_HANDLER_REGISTERED = False


def _close_renderers() -> None:
    # Renderers left to the garbage collector at interpreter exit outlive their EGL context and fail loudly.
    for renderer in list(_OPEN_RENDERERS):
        renderer.close()
    _OPEN_RENDERERS.clear()


def _track(renderer: mujoco.Renderer) -> None:
    global _EXIT_HANDLER_REGISTERED
    if not _EXIT_HANDLER_REGISTERED:
        # Registered after the first renderer exists, hence after mujoco's EGL module registered its own
        # display teardown: exit handlers run last-in first-out, so the renderers close while EGL still lives.
        atexit.register(_close_renderers)
        _EXIT_HANDLER_REGISTERED = True
    _OPEN_RENDERERS.add(renderer)


class CameraObservation(gym.ObservationWrapper):
    """
    Add offscreen-rendered camera images (uint8, channel-first, ``size × size``) to a Dict observation.
    Needs an offscreen GL backend (``MUJOCO_GL=egl`` on a headless machine).

    :param env: A MuJoCo env with a Dict observation space (Fetch tasks)
    :param cameras: Observation key → MuJoCo camera name, or free-camera settings (lookat, distance,
        azimuth, elevation)
    :param size: Height and width of every image
    :param keep_state: Keep the env's own observation keys next to the images (image + state)
    """

    def __init__(self, env: gym.Env, cameras: dict[str, str] | None = None, size: int = 84, keep_state: bool = True):
        super().__init__(env)
        self.cameras = dict(FETCH_CAMERAS if cameras is None else cameras)
        self._simulation = mujoco_env(env, "CameraObservation")
        if keep_state and not isinstance(env.observation_space, spaces.Dict):
            raise ValueError("keep_state needs a Dict observation space to add the images to (or keep_state=False)")
        model = self._simulation.model
        known = {model.camera(index).name for index in range(model.ncam)}
        unknown = {camera for camera in self.cameras.values() if isinstance(camera, str)} - known
        if unknown:
            raise ValueError(f"camera(s) {sorted(unknown)} are not in this MuJoCo model; it has {sorted(known)}")
        self.size = size
        self.keep_state = keep_state
        self._renderer: mujoco.Renderer | None = None
        image_space = spaces.Box(0, 255, (3, size, size), dtype=np.uint8)
        state = env.observation_space
        state_spaces = dict(state.spaces) if keep_state and isinstance(state, spaces.Dict) else {}
        self.observation_space = spaces.Dict({**state_spaces, **{key: image_space for key in self.cameras}})

    def _render(self, camera: CameraSpec) -> np.ndarray:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self._simulation.model, self.size, self.size)
            _track(self._renderer)
        if isinstance(camera, dict):
            free = mujoco.MjvCamera()
            free.type = mujoco.mjtCamera.mjCAMERA_FREE
            free.lookat[:] = camera["lookat"]
            free.distance, free.azimuth, free.elevation = camera["distance"], camera["azimuth"], camera["elevation"]
            self._renderer.update_scene(self._simulation.data, camera=free)
        else:
            self._renderer.update_scene(self._simulation.data, camera=camera)
        return np.ascontiguousarray(self._renderer.render().transpose(2, 0, 1))

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        # Fetch moves its goal marker only when rendering through env.render(); without this the images
        # would never show where the goal is.
        render_callback = getattr(self.env.unwrapped, "_render_callback", None)
        if render_callback is not None:
            render_callback()
        images = {key: self._render(camera) for key, camera in self.cameras.items()}
        state = dict(observation) if self.keep_state else {}
        return {**state, **images}

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
