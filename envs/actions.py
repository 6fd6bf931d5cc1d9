"""The one check every action passes before it reaches a simulator or an arm: the right shape, every entry finite."""

import numpy as np
from gymnasium import spaces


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
