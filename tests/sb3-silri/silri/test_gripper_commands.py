"""A discrete gripper whose range is not [-1, 1]: gym-hil's [0, 2] close / stay / open through SB3's scaling."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_silri import HGDAgger, SiLRI
from sb3_silri.silri.policies import validate_gripper_commands

#: gym-hil's end-effector action: three motion dims in [-1, 1] and the gripper in [0, 2].
GYM_HIL_ACTION_SPACE = spaces.Box(np.array([-1, -1, -1, 0], np.float32), np.array([1, 1, 1, 2], np.float32))


class GripperByState(gym.Env):
    """
    Three states shown one-hot; in state i the person, who always holds the controls, commands gripper value i
    (0, 1 or 2 in env units) and no motion, and reports it with LeRobot's keys.
    """

    observation_space = spaces.Box(0.0, 1.0, (3,), np.float32)
    action_space = GYM_HIL_ACTION_SPACE

    def __init__(self):
        self.state = 0
        self.executed: list[np.ndarray] = []

    def _obs(self) -> np.ndarray:
        return np.eye(3, dtype=np.float32)[self.state]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = int(self.np_random.integers(3))
        return self._obs(), {}

    def step(self, action):
        person = np.array([0.0, 0.0, 0.0, float(self.state)], np.float32)
        self.executed.append(person)
        self.state = int(self.np_random.integers(3))
        return self._obs(), 0.0, False, False, {"is_intervention": True, "teleop_action": person}


def _model(algorithm, env: gym.Env):
    # SiLRI fits its gripper head on β's schedule; HG-DAgger, which has no β, at every learner step.
    schedule = dict(behavior_kwargs=dict(pretrain_steps=50, update_interval=10, gradient_steps=20))
    return algorithm(
        "MlpPolicy",
        env,
        learning_starts=16,
        batch_size=32,
        policy_kwargs=dict(net_arch=[32, 32], discrete_gripper=True, gripper_commands=(-1.0, 0.0, 1.0)),
        seed=0,
        **(schedule if algorithm is SiLRI else {}),
    )


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", [SiLRI, HGDAgger])
def test_three_command_gripper_learns_gym_hil_units(algorithm):
    env = GripperByState()
    model = _model(algorithm, env)
    model.learn(400)
    # D_I holds the person's commands in the normalised space: 0 / 1 / 2 became -1 / 0 / +1, exactly.
    stored = model.intervention_buffer.actions[: model.intervention_buffer.size(), 0, -1]
    assert set(np.round(stored, 6).tolist()) == {-1.0, 0.0, 1.0}
    # The head predicts, and SB3 unscales, each command back to gym-hil's value in its state.
    for state in range(3):
        action, _ = model.predict(np.eye(3, dtype=np.float32)[state], deterministic=True)
        assert action[-1] == pytest.approx(float(state)), (state, action)


def test_command_index_is_the_nearest_command():
    model = _model(SiLRI, GripperByState())
    index = model.gripper.command_index(th.tensor([-1.0, -0.6, -0.1, 0.3, 0.6, 1.0]))
    assert index.tolist() == [0, 0, 1, 1, 2, 2]
    # The buffer of command values is part of the head, not something an optimizer trains.
    assert "command_values" not in dict(model.gripper.named_parameters())
    assert th.equal(model.gripper.state_dict()["command_values"], th.tensor([-1.0, 0.0, 1.0]))


def test_three_command_gripper_survives_save_and_load(tmp_path):
    env = GripperByState()
    model = _model(SiLRI, env)
    model.learn(40)
    model.save(tmp_path / "model")
    loaded = SiLRI.load(tmp_path / "model", env=env)
    assert loaded.gripper.commands == (-1.0, 0.0, 1.0)
    obs = np.eye(3, dtype=np.float32)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("commands", [(1.0,), (0.0, 0.0), (1.0, -1.0), (-2.0, 0.0, 1.0)])
def test_bad_gripper_commands_are_refused_with_the_fix(commands):
    with pytest.raises(ValueError, match=r"gripper_commands .*\(-1, 0, 1\) for close / stay / open"):
        validate_gripper_commands(commands)
