"""Scripted experts, simulated suboptimal humans and the gating rules."""

import gymnasium as gym
import numpy as np
import pytest

from silri_envs.copilots.simulated import PRECISION_PHASES, DistanceGate, SimulatedCopilot, SOPGate, SuboptimalHuman
from silri_envs.experts import EXPERTS, ScriptedExpert


def _registered(task: str):
    env_id = f"silri/{task}-v0"
    return pytest.param(task, marks=pytest.mark.skipif(env_id not in gym.registry, reason=f"{env_id} needs the gym-hil extra"))


@pytest.mark.parametrize("task", [_registered(task) for task in sorted(EXPERTS)])
def test_noiseless_expert_succeeds_in_at_least_95_percent(task):
    env = gym.make(f"silri/{task}-v0", copilot_profile="noiseless", gating="always")
    successes = []
    for episode in range(20):
        env.reset(seed=episode)
        done, info = False, {}
        while not done:
            _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
            done = terminated or truncated
            assert info["intervened"]
        successes.append(info["is_success"])
    assert np.mean(successes) >= 0.95


def _phase_spread(task: str, profile: str, episodes: int = 6) -> dict[str, float]:
    copilot = SimulatedCopilot(task, profile, "always", seed=0)
    env = gym.make(f"silri/{task}-v0", copilot=copilot)
    deviations: dict[str, list[np.ndarray]] = {}
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        done = False
        while not done:
            phase, expert = copilot.human.phase(obs), copilot.human.noiseless_action(obs)
            obs, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
            deviations.setdefault(phase, []).append(info["intervene_action"][:3] - expert[:3])
            done = terminated or truncated
    return {phase: float(np.std(np.stack(values))) for phase, values in deviations.items()}


@pytest.mark.parametrize("task", ["FetchPush", "FetchPickAndPlace"])
def test_humans_are_consistent_in_coarse_motion_and_noisy_in_precision_phases(task):
    skilled, unskilled = _phase_spread(task, "skilled"), _phase_spread(task, "unskilled")
    for spread in (skilled, unskilled):
        coarse = max(value for phase, value in spread.items() if phase not in PRECISION_PHASES)
        precise = min(value for phase, value in spread.items() if phase in PRECISION_PHASES)
        assert precise > 2 * coarse, spread
    for phase in skilled.keys() & unskilled.keys():
        assert unskilled[phase] > skilled[phase], (phase, skilled, unskilled)


def test_unknown_names_are_refused():
    with pytest.raises(ValueError, match="unknown human profile 'average'"):
        SuboptimalHuman("FetchPush", "average")
    with pytest.raises(ValueError, match="no scripted expert for 'FetchSlide'"):
        SuboptimalHuman("FetchSlide")
    with pytest.raises(ValueError, match="unknown gating mode 'sometimes'"):
        SimulatedCopilot("FetchPush", gating="sometimes")


class _Human:
    """A stand-in for the person inside the gate tests: fixed phase, fixed expert motion along +x."""

    #: Where the gripper is, as a Fetch expert reads it from the observation.
    expert = ScriptedExpert()

    def __init__(self, phase: str = "approach"):
        self._phase = phase

    def phase(self, obs):
        return self._phase

    def noiseless_action(self, obs):
        return np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)


def _obs(x: float = 1.3) -> dict:
    return {"observation": np.array([x, 0.75, 0.5] + [0.0] * 7)}


TOWARDS, AWAY = np.array([1.0, 0, 0, 0]), np.array([-1.0, 0, 0, 0])


def _run_episode(gate: SOPGate, actions: list[np.ndarray], success: bool, human=None) -> list[bool]:
    human = human or _Human()
    gate.reset()
    decisions = [gate(_obs(), action, human) for action in actions]
    gate.episode_end(success)
    return decisions


def test_sop_rule1_full_interventions_first_episodes():
    gate = SOPGate(initial_full_episodes=3)
    for _ in range(3):
        assert all(_run_episode(gate, [AWAY] * 5, success=True))
    assert not any(_run_episode(gate, [TOWARDS] * 5, success=True))


def test_sop_rule2_no_intervention_after_a_severe_deviation():
    gate = SOPGate(initial_full_episodes=0, deviation_steps=3)
    decisions = _run_episode(gate, [AWAY] * 3 + [TOWARDS] * 10, success=False)
    assert not any(decisions)
    assert gate.mode == "let_explore"
    assert sum(gate.deviation_places.values()) == 1


def test_sop_rule3_intervene_early_after_the_same_deviation_twice():
    gate = SOPGate(initial_full_episodes=0, deviation_steps=2, repeats_before_early=2)
    _run_episode(gate, [AWAY] * 2, success=False)
    assert not gate.early_places
    _run_episode(gate, [AWAY] * 2, success=False)
    assert len(gate.early_places) == 1
    # Next episode: the gate takes over at that place at once and guides through the phase.
    assert _run_episode(gate, [TOWARDS] * 3, success=True) == [True, True, True]
    assert not gate.early_places


def test_sop_rule4_full_demonstration_after_five_failures():
    gate = SOPGate(initial_full_episodes=0, failures_before_demo=5)
    for _ in range(5):
        assert not any(_run_episode(gate, [TOWARDS] * 3, success=False))
    assert all(_run_episode(gate, [TOWARDS] * 3, success=True))
    assert gate.consecutive_failures == 0
    assert not any(_run_episode(gate, [TOWARDS] * 3, success=False))


def test_distance_gate_holds_for_four_steps():
    gate = DistanceGate(threshold=0.8, hold_steps=4)
    gate.reset()
    human = _Human()
    decisions = [gate(_obs(), action, human) for action in [TOWARDS, AWAY, TOWARDS, TOWARDS, TOWARDS, TOWARDS]]
    assert decisions == [False, True, True, True, True, False]
