"""The copilot interface: whoever may take over the arm (a person on a device, or a simulated human)."""

import abc
from typing import Any

import numpy as np


class Copilot(abc.ABC):
    """
    Something that watches every step and may take over. A person on a teleop device and a simulated
    human implement the same three calls, so the intervention wrapper cannot tell them apart.
    """

    def reset(self, observation: Any, info: dict[str, Any], seed: int | None = None) -> None:  # noqa: B027 (optional hook)
        """
        Called at the start of every episode.

        :param observation: First observation of the episode
        :param info: Reset info
        :param seed: The seed the env was reset with, if any: a simulated copilot reseeds itself from it
        """

    @abc.abstractmethod
    def act(self, observation: Any, policy_action: np.ndarray) -> np.ndarray | None:
        """
        :param observation: The observation the policy acted on
        :param policy_action: What the policy wants to execute (env units)
        :return: The action the copilot executes instead (env units), or None to leave control to the policy
        """

    def episode_end(self, success: bool, intervention_steps: int, steps: int) -> None:  # noqa: B027 (optional hook)
        """
        Called once an episode is over, so that gating rules can look back on it.

        :param success: Whether the task was solved
        :param intervention_steps: How many steps the copilot executed
        :param steps: Length of the episode
        """

    def state_dict(self) -> dict[str, Any]:
        """
        :return: What the copilot has learned about the run so far, JSON-serialisable, for a checkpoint (a person
            remembers; a device has nothing to remember: empty)
        """
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:  # noqa: B027 (optional hook)
        """
        Restore what :meth:`state_dict` returned, when a run resumes from a checkpoint.

        :param state: The saved state
        """
