"""The UR backend above the ur_rtde boundary: a stand-in for the three RTDE interfaces (no UR simulator runs
here) that integrates servoL/speedL commands into a TCP pose, so that the env's clipping, gripper, reset
and safety handling run for real."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from silri_envs.robots.geometry import (
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_to_rotation_vector,
    rotation_vector_to_quaternion,
)
from silri_envs.robots.ur import UR_HOME_JOINTS, UREnv

BOX = ((-0.2, -0.5, 0.1), (0.2, -0.3, 0.4))
HOME_POSE = [0.0, -0.4, 0.3, np.pi, 0.0, 0.0]


class RTDE:
    """What the robot would do with ur_rtde's calls: servoL reaches its target, speedL integrates."""

    def __init__(self):
        self.pose = np.array(HOME_POSE, dtype=float)
        self.q = np.zeros(6)
        self.safety_mode = 1
        self.calls: list[tuple] = []
        self.outputs: dict[int, bool] = {}

    # RTDEControlInterface
    def servoL(self, pose, speed, acceleration, time, lookahead_time, gain):
        self.calls.append(("servoL", list(pose)))
        self.pose = np.array(pose, dtype=float)

    def speedL(self, velocity, acceleration, time):
        self.calls.append(("speedL", list(velocity)))
        self.pose[:3] += np.asarray(velocity[:3]) * time

    def servoStop(self):
        self.calls.append(("servoStop",))

    def speedStop(self):
        self.calls.append(("speedStop",))

    def moveJ(self, q, speed, acceleration):
        self.calls.append(("moveJ", list(q)))
        self.q, self.pose = np.array(q), np.array(HOME_POSE, dtype=float)

    def disconnect(self):
        self.calls.append(("disconnect",))

    # RTDEReceiveInterface
    def getActualTCPPose(self):
        return list(self.pose)

    def getActualQ(self):
        return list(self.q)

    def getSafetyMode(self):
        return self.safety_mode

    # RTDEIOInterface
    def setToolDigitalOut(self, output, value):
        self.calls.append(("setToolDigitalOut", output, value))
        self.outputs[output] = value

    # DashboardClient
    def unlockProtectiveStop(self):
        self.calls.append(("unlockProtectiveStop",))
        self.safety_mode = 1


def make_env(control_mode="servo", **kwargs):
    rtde = RTDE()
    env = UREnv(workspace=BOX, control_hz=1000, control_mode=control_mode, control=rtde, receive=rtde, io=rtde, **kwargs)
    return env, rtde


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.lists(st.floats(-1, 1), min_size=7, max_size=7), min_size=1, max_size=40),
    st.sampled_from(["servo", "speed"]),
)
def test_no_action_sequence_leaves_the_box(actions, control_mode):
    env, rtde = make_env(control_mode, rotation_limit=0.5)
    env.reset()
    low, high = (np.array(corner) for corner in BOX)
    for action in actions:
        obs, _, _, truncated, info = env.step(np.array(action))
        assert not truncated and env.observation_space.contains(obs)
        assert np.all(info["tcp_target"] >= low - 1e-9) and np.all(info["tcp_target"] <= high + 1e-9)
        assert np.all(rtde.pose[:3] >= low - 1e-6) and np.all(rtde.pose[:3] <= high + 1e-6)
        orientation = rotation_vector_to_quaternion(rtde.pose[3:])
        offset = quaternion_to_rotation_vector(quaternion_multiply(orientation, quaternion_conjugate(env._home_orientation)))
        assert np.linalg.norm(offset) <= 0.5 + 1e-6


def test_servo_and_speed_commands_gripper_and_reset():
    env, rtde = make_env("servo")
    obs, _ = env.reset()
    assert ("moveJ", list(UR_HOME_JOINTS)) in rtde.calls and rtde.outputs[0] is False
    env.step(np.array([1, 0, 0, 0, 0, 0, -1.0]))  # -1 closes (silri_envs.actions: +1 opens, as on every env)
    kind, pose = rtde.calls[-2]  # servoL, then the gripper output
    assert kind == "servoL" and pose[0] == pytest.approx(0.02) and rtde.outputs[0] is True
    obs, *_ = env.step(np.array([0, 0, -1, 0, 0, 0, -1.0]))
    assert obs["gripper_closed"][0] == 1.0 and obs["tcp_pose"][2] == pytest.approx(0.28)
    obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))  # +1 opens
    assert rtde.outputs[0] is False and obs["gripper_closed"][0] == 0.0

    env, rtde = make_env("speed")
    env.reset()
    env.step(np.array([0, 1, 0, 0, 0, 0, 1.0]))  # the gripper stays open: no output call after speedL
    kind, velocity = rtde.calls[-1]
    # speedL: the velocity that covers the step (2 cm) in one period (1 ms)
    assert kind == "speedL" and velocity[1] == pytest.approx(0.02 * 1000) and rtde.pose[1] == pytest.approx(-0.38)


def test_protective_stop_ends_the_episode_and_reset_needs_an_unlock():
    env, rtde = make_env("servo")
    env.reset()
    rtde.safety_mode = 3  # protective stop
    _, _, terminated, truncated, info = env.step(np.zeros(7))
    assert truncated and not terminated and info["reflex"] and rtde.calls[-1] == ("servoStop",)
    with pytest.raises(RuntimeError, match="protective stop"):
        env.reset()
    env.dashboard = rtde
    env.reset()
    assert ("unlockProtectiveStop",) in rtde.calls and rtde.safety_mode == 1


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"workspace": ((0.2, -0.5, 0.1), (-0.2, -0.3, 0.4))}, "three lower bounds below three upper bounds"),
        ({"control_hz": 0.0}, "control_hz must be positive"),
    ],
)
def test_bad_settings_are_refused_before_any_command(settings, message):
    # The checks of CartesianArmEnv, shared with FrankaEnv, run before the env touches the arm.
    rtde = RTDE()
    arguments = {"workspace": BOX, "control_hz": 1000} | settings
    with pytest.raises(ValueError, match=message):
        UREnv(**arguments, control=rtde, receive=rtde, io=rtde)
    assert rtde.calls == []
