"""Teleop copilots driven by events injected at the device-library boundary (pygame's queue, HID reports)."""

import os
import struct

import gymnasium as gym
import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
pygame = pytest.importorskip("pygame")

from silri_envs.copilots.devices import GamepadDevice, KeyboardDevice, SpaceMouseDevice  # noqa: E402
from silri_envs.copilots.teleop import TeleopCopilot, make_teleop_copilot  # noqa: E402
from silri_envs.wrappers import InterventionWrapper, SparseRewardWrapper  # noqa: E402


def _key(kind: int, name: str) -> None:
    pygame.event.post(pygame.event.Event(kind, key=pygame.key.key_code(name), mod=0, unicode="", scancode=0))


@pytest.fixture
def keyboard():
    device = KeyboardDevice()
    pygame.event.clear()
    return device


def test_keyboard_hold_to_engage_drives_a_fetch_arm(keyboard):
    env = InterventionWrapper(gym.make("FetchReach-v4"), TeleopCopilot(keyboard))
    env.reset(seed=0)
    policy_down = np.array([0.0, 0.0, -1.0, 0.0], dtype=np.float32)

    _, _, _, _, info = env.step(policy_down)
    assert not info["intervened"]  # nobody holds the dead-man key

    _key(pygame.KEYDOWN, "space")
    _key(pygame.KEYDOWN, "r")  # +z
    _key(pygame.KEYDOWN, "g")  # gripper toggles to close
    z = env.unwrapped._utils.get_site_xpos(env.unwrapped.model, env.unwrapped.data, "robot0:grip")[2]
    _, _, _, _, info = env.step(policy_down)
    assert info["intervened"]
    np.testing.assert_allclose(info["intervene_action"], [0, 0, 1, -1])
    assert env.unwrapped._utils.get_site_xpos(env.unwrapped.model, env.unwrapped.data, "robot0:grip")[2] > z

    _key(pygame.KEYUP, "space")
    _, _, _, _, info = env.step(policy_down)
    assert not info["intervened"]


def test_keyboard_toggle_mode_for_a_pedal():
    device = KeyboardDevice(engage_key="f12", engage_mode="toggle")
    pygame.event.clear()
    copilot = TeleopCopilot(device, action_dim=7)
    _key(pygame.KEYDOWN, "f12")
    _key(pygame.KEYUP, "f12")
    _key(pygame.KEYDOWN, "w")
    _key(pygame.KEYDOWN, "j")
    np.testing.assert_allclose(copilot.act(None, np.zeros(7)), [1, 0, 0, 0, 0, 1, 1])
    _key(pygame.KEYDOWN, "f12")  # second press releases control
    assert copilot.act(None, np.zeros(7)) is None
    with pytest.raises(ValueError, match="engage_mode must be"):
        KeyboardDevice(engage_mode="sometimes")


def test_gamepad_sticks_buttons_and_deadzone():
    device = GamepadDevice(joystick_index=None)
    pygame.event.clear()
    copilot = TeleopCopilot(device)
    post = pygame.event.post
    post(pygame.event.Event(pygame.JOYAXISMOTION, joy=0, instance_id=0, axis=1, value=-0.5))  # left stick up
    post(pygame.event.Event(pygame.JOYAXISMOTION, joy=0, instance_id=0, axis=0, value=0.05))  # inside the deadzone
    post(pygame.event.Event(pygame.JOYAXISMOTION, joy=0, instance_id=0, axis=3, value=-1.0))  # right stick up
    assert copilot.act(None, np.zeros(4)) is None  # not engaged yet
    post(pygame.event.Event(pygame.JOYBUTTONDOWN, joy=0, instance_id=0, button=5))
    post(pygame.event.Event(pygame.JOYBUTTONDOWN, joy=0, instance_id=0, button=0))
    np.testing.assert_allclose(copilot.act(None, np.zeros(4)), [0.5, 0.0, 1.0, -1.0])
    post(pygame.event.Event(pygame.JOYBUTTONUP, joy=0, instance_id=0, button=5))
    assert copilot.act(None, np.zeros(4)) is None


class FakeHidDevice:
    """The hidapi device object with the SpaceMouse's raw reports queued, as the USB stack would deliver them."""

    def __init__(self, reports: list[bytes]):
        self.reports = list(reports)
        self.nonblocking = False

    def set_nonblocking(self, value: bool) -> None:
        self.nonblocking = value

    def read(self, size: int) -> list[int]:
        return list(self.reports.pop(0)[:size]) if self.reports else []

    def close(self) -> None:
        self.reports = []


def _report(report_id: int, *values: int) -> bytes:
    return bytes([report_id]) + struct.pack(f"<{len(values)}h", *values)


def test_spacemouse_reports_become_end_effector_commands():
    hid = FakeHidDevice(
        [
            _report(1, 175, -350, 350),  # x right, y away from the user, z down (device frame)
            _report(2, 0, 0, 350),
            bytes([3, 0b01]),  # left button: engage
        ]
    )
    copilot = TeleopCopilot(SpaceMouseDevice(hid), action_dim=7)
    assert hid.nonblocking
    np.testing.assert_allclose(copilot.act(None, np.zeros(7)), [1.0, 0.5, -1.0, 0.0, 0.0, -1.0, 1.0])
    hid.reports = [bytes([3, 0b11])]  # right button pressed too: gripper toggles
    assert copilot.act(None, np.zeros(7))[-1] == -1.0
    hid.reports = [_report(1, 0, 0, 0, 0, 0, 0), bytes([3, 0b00])]  # one 13-byte report, buttons released
    assert copilot.act(None, np.zeros(7)) is None


def test_unknown_device_is_refused():
    with pytest.raises(ValueError, match="unknown teleop device 'joystick'"):
        make_teleop_copilot("joystick")


def test_label_keys_of_each_device_are_taken_once(keyboard):
    _key(pygame.KEYDOWN, "return")
    assert keyboard.take_label() is True and keyboard.take_label() is None
    _key(pygame.KEYDOWN, "backspace")
    assert keyboard.take_label() is False

    gamepad = GamepadDevice(joystick_index=None)
    pygame.event.clear()
    pygame.event.post(pygame.event.Event(pygame.JOYBUTTONDOWN, joy=0, instance_id=0, button=1))
    assert gamepad.take_label() is True
    pygame.event.post(pygame.event.Event(pygame.JOYBUTTONDOWN, joy=0, instance_id=0, button=2))
    assert gamepad.take_label() is False

    hid = FakeHidDevice([bytes([3, 0b100])])
    spacemouse = SpaceMouseDevice(hid, success_button_mask=0b100, failure_button_mask=0b1000)
    assert spacemouse.take_label() is True and not spacemouse.state.engaged and spacemouse.state.gripper == 1.0
    hid.reports = [bytes([3, 0b000]), bytes([3, 0b1000])]
    assert spacemouse.take_label() is False
    # The two-button default: no label bits, so the right button stays the gripper's.
    assert SpaceMouseDevice(FakeHidDevice([bytes([3, 0b11])])).take_label() is None


def test_operator_success_ends_the_episode_by_the_persons_word(keyboard):
    from silri_envs.wrappers.operator_labels import OperatorSuccess

    env = SparseRewardWrapper(OperatorSuccess(gym.make("FetchReach-v4", max_episode_steps=50), keyboard))
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert (reward, terminated, truncated, info["is_success"]) == (-0.05, False, False, False)
    _key(pygame.KEYDOWN, "return")
    _, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert (reward, terminated, truncated, info["is_success"], info["operator_label"]) == (10.0, True, False, True, True)
    _key(pygame.KEYDOWN, "backspace")  # pressed between episodes: dropped by the reset
    env.reset(seed=1)
    _, _, terminated, truncated, _ = env.step(np.zeros(4, dtype=np.float32))
    assert not terminated and not truncated
    _key(pygame.KEYDOWN, "backspace")
    _, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert (reward, terminated, truncated, info["is_success"]) == (-0.05, False, True, False)


def test_a_keyboard_copilot_goes_through_gym_make_and_its_spec_copies(keyboard):
    # Gymnasium deep-copies the spec (whose kwargs hold the copilot) whenever a wrapper reads it; the device's handle
    # is one physical device and is shared, not copied (issue 29, item 7).
    import copy

    import silri_envs  # noqa: F401

    copilot = TeleopCopilot(keyboard)
    env = gym.make("silri/FetchReach-v0", copilot=copilot)
    assert env.spec.kwargs["copilot"].device is keyboard
    assert copy.deepcopy(copilot).device is keyboard
    env.reset(seed=0)
    _key(pygame.KEYDOWN, "space")
    _key(pygame.KEYDOWN, "r")
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["intervened"] and info["intervene_action"][2] == pytest.approx(1.0)
    _key(pygame.KEYUP, "space")
    _key(pygame.KEYUP, "r")
    env.close()


def test_recording_with_a_gamepad_that_is_not_plugged_in_is_one_line(tmp_path, monkeypatch):
    from silri_envs.record import main as record_main

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    if pygame.joystick.get_init() and pygame.joystick.get_count() > 0:
        pytest.skip("a gamepad is plugged in")
    with pytest.raises(SystemExit, match=r"^silri_envs.record: no gamepad 0: pygame sees 0; plug one in$"):
        record_main(["--env-id", "silri/FetchReach-v0", "--device", "gamepad", "--episodes", "1", "--dataset-id", "x/y-v0"])
