"""Simulated, deliberately suboptimal humans: a scripted expert, a state-dependent noise model, and gating.

The paper's premise is that a person is consistent in coarse motion and inconsistent where precision
matters (its Fig. 1: the entropy of interventions varies along a trajectory). ``SuboptimalHuman`` turns a
scripted expert into such a person; a gate decides when that person takes over.
"""

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from silri_envs.copilots.base import Copilot
from silri_envs.experts import EXPERTS

#: Phases of the scripted experts in which a person needs precision.
PRECISION_PHASES = frozenset({"align", "descend", "grasp", "push", "place"})


@dataclass(frozen=True)
class PhaseNoise:
    """
    How a person deviates from the expert in one kind of phase.

    :param std: Std of the Gaussian noise on the motion dims (action units, fresh every step)
    :param bias: Size of a constant offset on the motion dims, in a direction drawn once per episode
    :param hesitation: Probability of a step without motion
    :param gripper_error: Probability that the gripper command is the wrong one
    """

    std: float
    bias: float = 0.0
    hesitation: float = 0.0
    gripper_error: float = 0.0


@dataclass(frozen=True)
class HumanProfile:
    """
    A simulated operator: noise in coarse and in precision phases, and speed relative to the script.

    :param name: Profile name
    :param coarse: Deviation in approach and transport
    :param precise: Deviation in alignment, contact, grasping and placing
    :param speed: Gain multiplier on the expert's motion (people are slower than scripts)
    """

    name: str
    coarse: PhaseNoise
    precise: PhaseNoise
    speed: float


PROFILES = {
    "skilled": HumanProfile(
        "skilled", coarse=PhaseNoise(std=0.05), precise=PhaseNoise(std=0.15, bias=0.03, hesitation=0.05), speed=0.7
    ),
    "unskilled": HumanProfile(
        "unskilled",
        coarse=PhaseNoise(std=0.08),
        precise=PhaseNoise(std=0.25, bias=0.05, hesitation=0.2, gripper_error=0.01),
        speed=0.6,
    ),
    "noiseless": HumanProfile("noiseless", coarse=PhaseNoise(std=0.0), precise=PhaseNoise(std=0.0), speed=1.0),
}


class SuboptimalHuman:
    """
    A scripted expert acted out by a person of a given profile.

    :param task: A task with a scripted expert: "FetchReach", "FetchPush", "FetchPickAndPlace" or "PandaPickCube"
    :param profile: A :class:`HumanProfile` or the name of one in ``PROFILES``
    :param seed: Seed of the person's randomness
    """

    def __init__(self, task: str, profile: HumanProfile | str = "unskilled", seed: int | None = None):
        if task not in EXPERTS:
            raise ValueError(f"no scripted expert for {task!r}; known tasks: {sorted(EXPERTS)}")
        if isinstance(profile, str):
            if profile not in PROFILES:
                raise ValueError(f"unknown human profile {profile!r}; known profiles: {sorted(PROFILES)}")
            profile = PROFILES[profile]
        self.task = task
        self.profile = profile
        self.expert = EXPERTS[task]()
        self.expert.gain *= profile.speed
        self.rng = np.random.default_rng(seed)
        self._bias_direction = np.zeros(3)
        self.new_episode()

    def new_episode(self) -> None:
        """Draw this episode's bias direction."""
        direction = self.rng.standard_normal(3)
        self._bias_direction = direction / np.linalg.norm(direction)

    def phase(self, obs: dict[str, Any]) -> str:
        """
        :param obs: Observation
        :return: The expert's task phase
        """
        return self.expert.phase(obs)

    def noiseless_action(self, obs: dict[str, Any]) -> np.ndarray:
        """
        :param obs: Observation
        :return: The scripted expert's action at this person's speed
        """
        return self.expert(obs)

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        """
        :param obs: Observation
        :return: What this person does (env units, inside the expert's action bounds)
        """
        expert = self.expert
        action = expert(obs).astype(np.float64)
        noise = self.profile.precise if self.phase(obs) in PRECISION_PHASES else self.profile.coarse
        if self.rng.random() < noise.hesitation:
            action[:3] = 0.0
        else:
            action[:3] += noise.std * self.rng.standard_normal(3) + noise.bias * self._bias_direction
        if noise.gripper_error > 0 and self.rng.random() < noise.gripper_error:
            # The wrong button: close instead of open, open for anything else (close, or no command at all).
            action[3] = expert.gripper_close if action[3] == expert.gripper_open else expert.gripper_open
        return np.clip(action, expert.action_low, expert.action_high).astype(np.float32)


class Gate:
    """Decides, step by step, whether the simulated person takes over."""

    def reset(self) -> None:
        """Start of an episode."""

    def __call__(self, obs: dict[str, Any], policy_action: np.ndarray, human: SuboptimalHuman) -> bool:
        raise NotImplementedError

    def episode_end(self, success: bool) -> None:
        """End of an episode."""

    def state_dict(self) -> dict[str, Any]:
        """:return: The gate's memory of past episodes, JSON-serialisable (none for a memoryless gate)"""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """:param state: What :meth:`state_dict` returned"""


class AlwaysGate(Gate):
    """Takes over on every step: demonstration recording."""

    def __call__(self, obs: dict[str, Any], policy_action: np.ndarray, human: SuboptimalHuman) -> bool:
        return True


class DistanceGate(Gate):
    """
    HG-DAgger-style gating: take over when the policy's motion is farther than ``threshold`` from the
    expert's, then keep control for ``hold_steps`` steps (RLIF and HG-DAgger hold interventions too).

    :param threshold: Euclidean distance between motion commands (action units) that triggers a takeover
    :param hold_steps: Steps the person keeps control once engaged
    """

    def __init__(self, threshold: float = 0.8, hold_steps: int = 4):
        self.threshold = threshold
        self.hold_steps = hold_steps
        self._remaining = 0

    def reset(self) -> None:
        self._remaining = 0

    def __call__(self, obs: dict[str, Any], policy_action: np.ndarray, human: SuboptimalHuman) -> bool:
        if self._remaining == 0:
            distance = np.linalg.norm(np.asarray(policy_action)[:3] - human.noiseless_action(obs)[:3])
            if distance > self.threshold:
                self._remaining = self.hold_steps
        if self._remaining > 0:
            self._remaining -= 1
            return True
        return False


@dataclass(eq=False)
class SOPGate(Gate):
    """
    The paper's Intervention Standard Operating Procedure (appendix), all four rules:

    1. take over for whole episodes for the first ``initial_full_episodes`` episodes;
    2. after a severe deviation, do not intervene: let the robot explore until the episode ends;
    3. once a severe deviation has been seen twice at the same place, take over in the next episode as
       soon as the robot gets there, and guide it through that phase;
    4. after ``failures_before_demo`` failed episodes in a row, take over for the whole next episode.

    A severe deviation is ``deviation_steps`` steps in a row whose motion points away from the expert's
    (cosine below ``deviation_cosine``). "The same place" is the expert's phase and the gripper position
    on a grid of ``cell_size`` metres.

    :param initial_full_episodes: Episodes of full intervention at the start (paper: 3 to 5)
    :param failures_before_demo: Consecutive failures that trigger a full demonstration (paper: 5)
    :param deviation_steps: Consecutive deviating steps that make a severe deviation
    :param deviation_cosine: Cosine between policy and expert motion below which a step deviates
    :param repeats_before_early: Severe deviations at one place before intervening there early (paper: 2)
    :param cell_size: Grid size of "the same place" (m)
    :param position_of: Maps an observation to the gripper position; None asks the human's expert
    """

    initial_full_episodes: int = 4
    failures_before_demo: int = 5
    deviation_steps: int = 3
    deviation_cosine: float = 0.0
    repeats_before_early: int = 2
    cell_size: float = 0.05
    position_of: Callable[[dict[str, Any]], np.ndarray] | None = None
    # The gate's memory (``state_dict``) and the current episode's.
    episodes: int = field(default=0, init=False)
    consecutive_failures: int = field(default=0, init=False)
    deviation_places: Counter[tuple[Any, ...]] = field(default_factory=Counter, init=False)
    early_places: set[tuple[Any, ...]] = field(default_factory=set, init=False)
    mode: str = field(default="full", init=False)
    _deviating_steps: int = field(default=0, init=False, repr=False)
    _first_deviating_place: tuple[Any, ...] | None = field(default=None, init=False, repr=False)
    _guiding_phase: str | None = field(default=None, init=False, repr=False)

    def _place(self, obs: dict[str, Any], phase: str, human: SuboptimalHuman) -> tuple[Any, ...]:
        position = self.position_of(obs) if self.position_of is not None else human.expert.gripper_position(obs)
        cell = np.floor(np.asarray(position) / self.cell_size).astype(int)
        return (phase, *cell.tolist())

    def reset(self) -> None:
        if self.episodes < self.initial_full_episodes or self.consecutive_failures >= self.failures_before_demo:
            self.mode = "full"
        else:
            self.mode = "watch"
        self._deviating_steps = 0
        self._first_deviating_place = None
        self._guiding_phase = None

    def __call__(self, obs: dict[str, Any], policy_action: np.ndarray, human: SuboptimalHuman) -> bool:
        if self.mode == "full":
            return True
        if self.mode == "let_explore":
            return False
        phase = human.phase(obs)
        place = self._place(obs, phase, human)
        if self._guiding_phase is not None:
            if phase == self._guiding_phase:
                return True
            self._guiding_phase = None
        if place in self.early_places:
            self.early_places.discard(place)
            self.deviation_places.pop(place, None)
            self._guiding_phase = phase
            return True
        expert_motion = human.noiseless_action(obs)[:3]
        policy_motion = np.asarray(policy_action, dtype=np.float64)[:3]
        norms = np.linalg.norm(expert_motion) * np.linalg.norm(policy_motion)
        deviating = norms > 1e-6 and float(expert_motion @ policy_motion) / norms < self.deviation_cosine
        if deviating:
            if self._deviating_steps == 0:
                self._first_deviating_place = place
            self._deviating_steps += 1
            if self._deviating_steps >= self.deviation_steps:
                assert self._first_deviating_place is not None
                self.deviation_places[self._first_deviating_place] += 1
                if self.deviation_places[self._first_deviating_place] >= self.repeats_before_early:
                    self.early_places.add(self._first_deviating_place)
                self.mode = "let_explore"
        else:
            self._deviating_steps = 0
        return False

    def episode_end(self, success: bool) -> None:
        self.episodes += 1
        was_demo = self.mode == "full"
        self.consecutive_failures = 0 if success or was_demo else self.consecutive_failures + 1

    def state_dict(self) -> dict[str, Any]:
        # The rules' memory across episodes: how many episodes (rule 1), failures in a row (rule 4), and where severe
        # deviations were seen (rule 3). Within-episode state restarts with the next episode anyway.
        return {
            "episodes": self.episodes,
            "consecutive_failures": self.consecutive_failures,
            "deviation_places": [[list(place), count] for place, count in self.deviation_places.items()],
            "early_places": [list(place) for place in sorted(self.early_places, key=str)],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episodes = int(state["episodes"])
        self.consecutive_failures = int(state["consecutive_failures"])
        self.deviation_places = Counter({tuple(place): int(count) for place, count in state["deviation_places"]})
        self.early_places = {tuple(place) for place in state["early_places"]}


GATES: dict[str, Callable[..., Gate]] = {"sop": SOPGate, "always": AlwaysGate, "distance": DistanceGate}


class SimulatedCopilot(Copilot):
    """
    A simulated person at the controls: a :class:`SuboptimalHuman` and a gate deciding when it takes over.

    :param task: A task with a scripted expert (see :class:`SuboptimalHuman`)
    :param profile: "skilled", "unskilled", "noiseless" or a :class:`HumanProfile`
    :param gating: "sop", "always", "distance", or a :class:`Gate`
    :param seed: Seed of the person's randomness
    :param gate_kwargs: Keyword arguments of the gate when ``gating`` is a name
    """

    def __init__(
        self,
        task: str,
        profile: HumanProfile | str = "unskilled",
        gating: str | Gate = "sop",
        seed: int | None = None,
        **gate_kwargs: Any,
    ):
        self.human = SuboptimalHuman(task, profile, seed=seed)
        if isinstance(gating, str):
            if gating not in GATES:
                raise ValueError(f"unknown gating mode {gating!r}; known modes: {sorted(GATES)}")
            gating = GATES[gating](**gate_kwargs)
        self.gate = gating

    def reset(self, observation: Any, info: dict[str, Any], seed: int | None = None) -> None:
        if seed is not None:
            self.human.rng = np.random.default_rng(seed)
        self.human.new_episode()
        self.gate.reset()

    def act(self, observation: Any, policy_action: np.ndarray) -> np.ndarray | None:
        if self.gate(observation, policy_action, self.human):
            return self.human(observation)
        return None

    def episode_end(self, success: bool, intervention_steps: int, steps: int) -> None:
        self.gate.episode_end(success)

    def state_dict(self) -> dict[str, Any]:
        return {"gate": self.gate.state_dict(), "rng": self.human.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.gate.load_state_dict(state["gate"])
        self.human.rng.bit_generator.state = state["rng"]
