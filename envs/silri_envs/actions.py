"""Conventions every action obeys, written once: the gripper's sign, and the check an action passes before it reaches a
simulator or an arm (the right shape, every entry finite)."""

import numpy as np
from gymnasium import spaces

#: The gripper command of every env, copilot, device and policy head here, Fetch's sign: +1 opens, -1 closes. What a
#: person presses on a device ("open") is what the arm does, on Fetch, the Franka and the UR alike.
GRIPPER_OPEN = 1.0
GRIPPER_CLOSE = -1.0


def gripper_closes(command: float) -> bool:
    """
    :param command: The gripper dimension of an action (normalised, [-1, 1])
    :return: Whether it commands the gripper closed (below zero; zero and above keep it open)
    """
    return bool(command < 0.0)


def checked_action(action: object, action_space: spaces.Box, source: str) -> np.ndarray:
    """
    :param action: An action from a policy, a copilot or a teleop device
    :param action_space: The space it must belong to
    :param source: Who produced it, for the error ("the policy", "the copilot (SimulatedCopilot)", ...)
    :return: The action as an array of the space's dtype
    :raises ValueError: If it has another shape (a scalar is not broadcast) or a NaN / inf entry, naming both
    """
    array = np.asarray(action, dtype=np.float64)
    if array.shape != action_space.shape:
        raise ValueError(
            f"the action from {source} has shape {array.shape}, the env expects {action_space.shape}: refusing to send it "
            f"(a scalar is not broadcast to every dimension)"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(
            f"the action from {source}, {array.tolist()}, is not finite (NaN or inf): refusing to send it to the arm; "
            f"check the network's weights or the device"
        )
    return array.astype(action_space.dtype)
