"""What the actor sends the learner: numbered chunks of consecutive transitions of one episode."""

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_silri.common.callbacks import EPISODE_STATS
from sb3_silri.common.interventions import INTERVENE_ACTION, INTERVENED

Observation = np.ndarray | dict[str, np.ndarray]


@dataclass
class TransitionChunk:
    """
    Consecutive transitions of one episode, in the env's units (actions as executed: the human's where the
    human intervened). ``sequence`` numbers the chunks of one actor from 1 without gaps, which lets the
    learner drop a chunk it already has when the actor re-sends after a reconnection.

    :param actor_id: Name of the actor that recorded the chunk
    :param sequence: 1, 2, ... per actor
    :param observations: Observation before each step
    :param next_observations: Observation after each step (the terminal one at an episode's end)
    :param actions: Executed actions (env units)
    :param rewards: Rewards
    :param terminations: Whether each step ended the episode by termination
    :param truncations: Whether each step ended the episode by truncation
    :param intervened: Whether the human executed each step
    :param episode_stats: The intervention wrapper's episode statistics when the chunk ends an episode
    """

    actor_id: str
    sequence: int
    observations: list[Observation] = field(default_factory=list)
    next_observations: list[Observation] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    terminations: list[bool] = field(default_factory=list)
    truncations: list[bool] = field(default_factory=list)
    intervened: list[bool] = field(default_factory=list)
    episode_stats: dict[str, Any] | None = None

    def __len__(self) -> int:
        return len(self.actions)

    def append(
        self,
        obs: Observation,
        policy_action: np.ndarray,
        next_obs: Observation,
        reward: float,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
    ) -> None:
        """Record one env step; the executed action is the human's when ``info`` says the human intervened."""
        intervened = bool(info.get(INTERVENED, False))
        executed = info[INTERVENE_ACTION] if intervened else policy_action
        self.observations.append(obs)
        self.next_observations.append(next_obs)
        self.actions.append(np.asarray(executed, dtype=np.float32).copy())
        self.rewards.append(float(reward))
        self.terminations.append(bool(terminated))
        self.truncations.append(bool(truncated))
        self.intervened.append(intervened)
        if (terminated or truncated) and EPISODE_STATS in info:
            self.episode_stats = dict(info[EPISODE_STATS])
