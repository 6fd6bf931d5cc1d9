"""Cameras for the real-arm envs, through OpenCV: any ``cv2.VideoCapture`` source, resized to the policy's
input and put channel-first."""

from typing import Any, Protocol

import cv2
import numpy as np


class FrameSource(Protocol):
    """What the env needs of a camera: OpenCV's ``read()`` and ``release()``."""

    def read(self) -> tuple[bool, np.ndarray]: ...

    def release(self) -> None: ...


class Camera:
    """
    A frame source whose frames come out as ``(3, size, size)`` uint8 RGB. A failed read raises instead of
    feeding the policy a stale or black frame.

    :param source: A ``cv2.VideoCapture`` or anything with its ``read()`` / ``release()``
    :param size: Output height and width
    :param name: Used in error messages
    """

    def __init__(self, source: FrameSource, size: int, name: str = "camera"):
        self.source = source
        self.size = size
        self.name = name

    def read(self) -> np.ndarray:
        ok, frame = self.source.read()
        if not ok or frame is None:
            raise RuntimeError(f"{self.name}: no frame from the camera (unplugged, or the stream ended)")
        frame = cv2.resize(frame, (self.size, self.size), interpolation=cv2.INTER_AREA)
        # OpenCV delivers BGR (or grey)
        frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB if frame.ndim == 2 else cv2.COLOR_BGR2RGB)
        return np.ascontiguousarray(frame.transpose(2, 0, 1))

    def release(self) -> None:
        self.source.release()


def open_camera(source: Any, size: int) -> Camera:
    """
    :param source: A device index (0, 1, ...), a video file or stream URL, or an object with ``read()``
    :param size: Output height and width
    :return: The camera
    """
    if isinstance(source, int | str):
        capture = cv2.VideoCapture(source)
        if not capture.isOpened():
            raise RuntimeError(f"cannot open camera {source!r} with OpenCV (check the device index or URL)")
        return Camera(capture, size, name=f"camera {source!r}")
    return Camera(source, size)
