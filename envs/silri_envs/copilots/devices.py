"""Teleoperation devices: a person's keyboard, gamepad or SpaceMouse as a stream of :class:`TeleopState`
(:class:`silri_envs.copilots.teleop.TeleopCopilot` turns it into takeovers).

Libraries: pygame (SDL) for keyboard and gamepad events, hidapi for the SpaceMouse's raw HID reports.
Every device turns its events into a :class:`TeleopState`: whether the person holds control (a dead-man
button, a foot pedal, or a toggle), the end-effector translation and rotation commands in [-1, 1], and
the gripper command. Most USB foot pedals present themselves as a keyboard key or a HID button, so a
pedal is configured as the device's engage key or button. Two more keys (or buttons) let the person label
what the robot did: "this is a success" and "this is not", for the success classifier's corrections and
for ending a demonstration that succeeded (:meth:`TeleopDevice.take_label`).
"""

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np


@dataclass
class TeleopState:
    """
    What a person is commanding right now.

    :param engaged: Whether the person holds control
    :param translation: x, y, z command in [-1, 1]
    :param rotation: roll, pitch, yaw command in [-1, 1]
    :param gripper: +1 to open, -1 to close (:data:`silri_envs.actions.GRIPPER_OPEN`, the convention of every env)
    :param label: The person's last success (True) or failure (False) label not yet taken, or None
    """

    engaged: bool = False
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gripper: float = 1.0
    label: bool | None = None


class TeleopDevice:
    """A source of :class:`TeleopState`; ``poll`` drains the device's pending events."""

    state: TeleopState

    def poll(self) -> TeleopState:
        raise NotImplementedError

    @property
    def has_labels(self) -> bool:
        """Whether the device has success/failure keys (or buttons) at all."""
        return True

    def take_label(self) -> bool | None:
        """
        :return: The success (True) or failure (False) label the person gave since the last call, or None;
            a press is returned once
        """
        label, self.state.label = self.poll().label, None
        return label

    def close(self) -> None:
        """Release the device."""

    def __deepcopy__(self, memo: dict[int, Any]) -> "TeleopDevice":
        # One physical device, one handle: Gymnasium deep-copies an env's spec (its kwargs hold the copilot) each time
        # a wrapper reads it, and a copy of a device would be a second reader of the same events, or fail to copy.
        return self


def _init_pygame(joystick: bool) -> Any:
    import os

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # Headless: SDL's dummy video driver still queues joystick and injected events.
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import pygame

    if not pygame.display.get_init():
        pygame.display.init()
    if joystick and not pygame.joystick.get_init():
        pygame.joystick.init()
    return pygame


class KeyboardDevice(TeleopDevice):
    """
    Keyboard teleoperation through pygame's event queue. Defaults: W/S ±x, A/D ±y, R/F ±z, I/K pitch,
    J/L yaw, U/O roll, G toggles the gripper, holding SPACE engages (``engage_mode="hold"``) or each press
    of it toggles control (``engage_mode="toggle"``, e.g. for a pedal that sends a key); RETURN labels
    success, BACKSPACE failure. SDL delivers key presses to a focused window only: the device opens a small
    one ("sb3-silri teleop"), which must have the focus while the person types (it needs a desktop session;
    on a headless computer use a gamepad or SpaceMouse).

    :param engage_key: pygame key name that engages control
    :param engage_mode: "hold" (dead-man) or "toggle"
    :param gripper_key: pygame key name that toggles the gripper
    :param success_key: pygame key name that labels success
    :param failure_key: pygame key name that labels failure
    """

    #: Per axis (x, y, z): the key that commands + and the key that commands −.
    TRANSLATION_KEYS: ClassVar[tuple[tuple[str, str], ...]] = (("w", "s"), ("a", "d"), ("r", "f"))
    #: Per axis (roll, pitch, yaw): the key that commands + and the key that commands −.
    ROTATION_KEYS: ClassVar[tuple[tuple[str, str], ...]] = (("u", "o"), ("i", "k"), ("j", "l"))

    def __init__(
        self,
        engage_key: str = "space",
        engage_mode: str = "hold",
        gripper_key: str = "g",
        success_key: str = "return",
        failure_key: str = "backspace",
    ):
        if engage_mode not in ("hold", "toggle"):
            raise ValueError(f"engage_mode must be 'hold' or 'toggle', got {engage_mode!r}")
        self.pygame = _init_pygame(joystick=False)
        if self.pygame.display.get_surface() is None:
            self.pygame.display.set_mode((360, 40))
            self.pygame.display.set_caption("sb3-silri teleop: keep this window focused")
        pygame = self.pygame
        # poll() takes key events only: events of other kinds that a window produces would fill SDL's queue.
        pygame.event.set_blocked(
            [
                pygame.MOUSEMOTION,
                pygame.MOUSEBUTTONDOWN,
                pygame.MOUSEBUTTONUP,
                pygame.MOUSEWHEEL,
                pygame.TEXTINPUT,
                pygame.TEXTEDITING,
            ]
        )
        self.engage_key = self.pygame.key.key_code(engage_key)
        self.gripper_key = self.pygame.key.key_code(gripper_key)
        self.label_keys = {self.pygame.key.key_code(success_key): True, self.pygame.key.key_code(failure_key): False}
        self.engage_mode = engage_mode
        self._down: set[int] = set()
        self.state = TeleopState()

    def poll(self) -> TeleopState:
        pygame = self.pygame
        for event in pygame.event.get([pygame.KEYDOWN, pygame.KEYUP]):
            if event.type == pygame.KEYDOWN:
                self._down.add(event.key)
                if event.key == self.gripper_key:
                    self.state.gripper = -self.state.gripper
                if event.key in self.label_keys:
                    self.state.label = self.label_keys[event.key]
                if event.key == self.engage_key and self.engage_mode == "toggle":
                    self.state.engaged = not self.state.engaged
            else:
                self._down.discard(event.key)
        if self.engage_mode == "hold":
            self.state.engaged = self.engage_key in self._down
        self.state.translation = self._axes(self.TRANSLATION_KEYS)
        self.state.rotation = self._axes(self.ROTATION_KEYS)
        return self.state

    def _axes(self, keys: tuple[tuple[str, str], ...]) -> np.ndarray:
        held = [[self.pygame.key.key_code(name) in self._down for name in pair] for pair in keys]
        return np.array([float(plus) - float(minus) for plus, minus in held])


class GamepadDevice(TeleopDevice):
    """
    Gamepad teleoperation through pygame's joystick events (SDL's game-controller layout). Left stick:
    x (up is +x) and y (left is +y); right stick vertical: z; right stick horizontal: yaw; holding the
    right shoulder button engages; button A toggles the gripper; B labels success, X failure.

    :param joystick_index: Which joystick; None attaches no joystick (events still arrive once posted)
    :param engage_button: Button that engages control while held
    :param gripper_button: Button that toggles the gripper
    :param deadzone: Stick deflection ignored around the centre
    :param success_button: Button that labels success
    :param failure_button: Button that labels failure
    """

    def __init__(
        self,
        joystick_index: int | None = 0,
        engage_button: int = 5,
        gripper_button: int = 0,
        deadzone: float = 0.1,
        success_button: int = 1,
        failure_button: int = 2,
    ):
        self.pygame = _init_pygame(joystick=True)
        self.joystick = None
        if joystick_index is not None:
            if self.pygame.joystick.get_count() <= joystick_index:
                raise RuntimeError(f"no gamepad {joystick_index}: pygame sees {self.pygame.joystick.get_count()}; plug one in")
            self.joystick = self.pygame.joystick.Joystick(joystick_index)
        self.engage_button = engage_button
        self.gripper_button = gripper_button
        self.label_buttons = {success_button: True, failure_button: False}
        self.deadzone = deadzone
        self._axes = np.zeros(4)
        self.state = TeleopState()

    def poll(self) -> TeleopState:
        pygame = self.pygame
        for event in pygame.event.get([pygame.JOYAXISMOTION, pygame.JOYBUTTONDOWN, pygame.JOYBUTTONUP]):
            if event.type == pygame.JOYAXISMOTION and event.axis < 4:
                self._axes[event.axis] = 0.0 if abs(event.value) < self.deadzone else float(event.value)
            elif event.type == pygame.JOYBUTTONDOWN:
                if event.button == self.engage_button:
                    self.state.engaged = True
                elif event.button == self.gripper_button:
                    self.state.gripper = -self.state.gripper
                elif event.button in self.label_buttons:
                    self.state.label = self.label_buttons[event.button]
            elif event.type == pygame.JOYBUTTONUP and event.button == self.engage_button:
                self.state.engaged = False
        left_x, left_y, right_x, right_y = self._axes
        # Sticks report +1 for down and right.
        self.state.translation = np.clip(np.array([-left_y, -left_x, -right_y]), -1.0, 1.0)
        self.state.rotation = np.array([0.0, 0.0, -right_x])
        return self.state


#: USB vendor ids of 3Dconnexion devices (newer devices, and the older ones sold under Logitech's id).
SPACEMOUSE_VENDOR_IDS = (0x256F, 0x046D)


class SpaceMouseDevice(TeleopDevice):
    """
    3Dconnexion SpaceMouse over raw HID reports (hidapi): report 1 carries x, y, z translation (and on
    newer devices rotation too, in one 13-byte report), report 2 rotation, report 3 the buttons. Holding
    the left button engages; the right button toggles the gripper. The two-button models have no button
    left for labels (use a second device for them, e.g. ``label_device="keyboard"`` of the arm tasks);
    models with more buttons can name theirs.

    :param hid_device: An opened hidapi device; None opens the first SpaceMouse found
    :param full_scale: Raw reading that maps to 1.0 (about 350 on most models)
    :param engage_button_mask: Button bit that engages while held
    :param gripper_button_mask: Button bit that toggles the gripper
    :param success_button_mask: Button bit that labels success (None: no success label)
    :param failure_button_mask: Button bit that labels failure (None: no failure label)
    """

    def __init__(
        self,
        hid_device: Any = None,
        full_scale: float = 350.0,
        engage_button_mask: int = 0x1,
        gripper_button_mask: int = 0x2,
        success_button_mask: int | None = None,
        failure_button_mask: int | None = None,
    ):
        self.device = hid_device if hid_device is not None else self._open()
        self.device.set_nonblocking(True)
        self.full_scale = full_scale
        self.engage_button_mask = engage_button_mask
        self.gripper_button_mask = gripper_button_mask
        self.label_masks = {mask: label for mask, label in ((success_button_mask, True), (failure_button_mask, False)) if mask}
        self._buttons = 0
        self.state = TeleopState()

    @staticmethod
    def _open() -> Any:
        import hid

        for info in hid.enumerate():
            if info["vendor_id"] in SPACEMOUSE_VENDOR_IDS and "space" in (info.get("product_string") or "").lower():
                device = hid.device()
                device.open_path(info["path"])
                return device
        raise RuntimeError("no SpaceMouse found among the HID devices; plug it in and check its udev permissions")

    @property
    def has_labels(self) -> bool:
        return bool(self.label_masks)

    def _axes(self, payload: bytes) -> np.ndarray:
        x, y, z = struct.unpack("<hhh", bytes(payload[:6]))
        # The device's frame: +y towards the user, +z down; the arm's: +x forward, +z up.
        return np.clip(np.array([-y, x, -z], dtype=np.float64) / self.full_scale, -1.0, 1.0)

    def poll(self) -> TeleopState:
        while True:
            report = self.device.read(13)
            if not report:
                break
            report_id, payload = report[0], report[1:]
            if report_id == 1:
                self.state.translation = self._axes(payload)
                if len(payload) >= 12:
                    self.state.rotation = self._axes(payload[6:12])
            elif report_id == 2:
                self.state.rotation = self._axes(payload)
            elif report_id == 3:
                buttons = int(payload[0])
                pressed = buttons & ~self._buttons
                if pressed & self.gripper_button_mask:
                    self.state.gripper = -self.state.gripper
                for mask, label in self.label_masks.items():
                    if pressed & mask:
                        self.state.label = label
                self.state.engaged = bool(buttons & self.engage_button_mask)
                self._buttons = buttons
        return self.state

    def close(self) -> None:
        self.device.close()


DEVICES: dict[str, Callable[..., TeleopDevice]] = {
    "keyboard": KeyboardDevice,
    "gamepad": GamepadDevice,
    "spacemouse": SpaceMouseDevice,
}


def make_teleop_device(device: str, **device_kwargs: Any) -> TeleopDevice:
    """
    :param device: "keyboard", "gamepad" or "spacemouse"
    :param device_kwargs: Keyword arguments of the device
    :return: The device
    """
    if device not in DEVICES:
        raise ValueError(f"unknown teleop device {device!r}; known devices: {sorted(DEVICES)}")
    return DEVICES[device](**device_kwargs)
