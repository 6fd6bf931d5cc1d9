"""Injects a copilot's takeovers into the action stream and reports them through the info contract."""

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from silri_envs.actions import checked_action
from silri_envs.copilots.base import Copilot

#: Keys of the info contract (compatible with HIL-SERL's): whether the executed action was the human's,
#: and that action in env units.
INTERVENED = "intervened"
INTERVENE_ACTION = "intervene_action"
#: Key of the per-episode statistics put in the final step's info.
EPISODE_STATS = "hil_episode"


class InterventionWrapper(gym.Wrapper):
    """
    Ask a copilot at every step whether it takes over; if it does, execute its action instead of the
    policy's. Every step's info carries ``intervened`` and, when True, ``intervene_action`` (the executed
    action, env units). The last step of an episode also carries ``hil_episode``: intervention steps,
    steps, intervention ratio, success, and autonomous success (solved with no human step).

    :param env: Environment whose ``info["is_success"]`` tells success
    :param copilot: The copilot
    """

    def __init__(self, env: gym.Env, copilot: Copilot):
        super().__init__(env)
        self.copilot = copilot
        self._last_obs: Any = None
        self._intervention_steps = 0
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs, self._intervention_steps, self._steps = obs, 0, 0
        self.copilot.reset(obs, info, seed=seed)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        assert isinstance(self.action_space, gym.spaces.Box)
        action = checked_action(action, self.action_space, "the policy")
        human_action = self.copilot.act(self._last_obs, action)
        intervened = human_action is not None
        if intervened:
            human_action = checked_action(human_action, self.action_space, f"the copilot ({type(self.copilot).__name__})")
            action = np.clip(human_action, self.action_space.low, self.action_space.high)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._last_obs = obs
        self._steps += 1
        self._intervention_steps += int(intervened)
        info = dict(info)
        info[INTERVENED] = intervened
        if intervened:
            info[INTERVENE_ACTION] = action
        if terminated or truncated:
            success = bool(info.get("is_success", False))
            info[EPISODE_STATS] = {
                "intervention_steps": self._intervention_steps,
                "steps": self._steps,
                "intervention_ratio": self._intervention_steps / self._steps,
                "success": success,
                "autonomous_success": success and self._intervention_steps == 0,
            }
            self.copilot.episode_end(success, self._intervention_steps, self._steps)
        return obs, reward, terminated, truncated, info
