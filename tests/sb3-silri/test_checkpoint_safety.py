"""What a checkpoint must never do (issue 29): hold non-finite weights, run code from a shared folder, or miss a NaN in
an episode's last observation."""

import pathlib
import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_silri import SiLRI
from sb3_silri.common.callbacks import HILCheckpointCallback
from sb3_silri.common.checkpoints import load_model_checkpoint, save_model_checkpoint


def _normalised_pendulum() -> VecNormalize:
    return VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1", max_episode_steps=10)]), norm_reward=False)


class PoisonedFinalObservation(gym.Wrapper):
    """Pendulum whose first episode ends on an observation with one NaN entry."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.episodes = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if (terminated or truncated) and self.episodes == 0:
            obs = obs.copy()
            obs[1] = np.nan
        if terminated or truncated:
            self.episodes += 1
        return obs, reward, terminated, truncated, info


def test_a_nan_in_an_episodes_last_observation_is_refused_before_it_is_stored():
    model = SiLRI("MlpPolicy", PoisonedFinalObservation(gym.make("Pendulum-v1", max_episode_steps=10)), learning_starts=5)
    with pytest.raises(ValueError, match=r"non-finite final 'observation' at env step 10: nothing was stored"):
        model.learn(30)
    assert model.replay_buffer.size() == 9  # the nine steps before it
    assert all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


def test_no_checkpoint_is_written_from_non_finite_weights(tmp_path):
    model = SiLRI("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=10), learning_starts=5, seed=0)
    model.learn(20)
    with th.no_grad():
        next(model.policy.actor.parameters())[0, 0] = float("nan")
    folder = tmp_path / "step"
    folder.mkdir()
    with pytest.raises(ValueError, match=r"model's actor\.\S+ is not finite at env step 20: .* no checkpoint was written"):
        save_model_checkpoint(model, str(folder))
    assert list(folder.iterdir()) == []


def test_the_normalisers_statistics_are_arrays_and_come_back_exactly(tmp_path):
    model = SiLRI("MlpPolicy", _normalised_pendulum(), learning_starts=5, seed=0)
    model.learn(30, callback=HILCheckpointCallback(str(tmp_path / "ckpt"), save_freq=30))
    (folder,) = (tmp_path / "ckpt").glob("step_*")
    assert not (folder / "vecnormalize.pkl").exists()
    with np.load(folder / "vecnormalize.npz", allow_pickle=False) as saved:
        assert saved["obs/count"] == pytest.approx(model.get_vec_normalize_env().obs_rms.count)
    resumed = SiLRI("MlpPolicy", _normalised_pendulum(), learning_starts=5, seed=1)
    load_model_checkpoint(resumed, str(folder))
    ours, theirs = model.get_vec_normalize_env(), resumed.get_vec_normalize_env()
    assert np.array_equal(ours.obs_rms.mean, theirs.obs_rms.mean) and np.array_equal(ours.obs_rms.var, theirs.obs_rms.var)
    assert ours.obs_rms.count == theirs.obs_rms.count and ours.ret_rms.count == theirs.ret_rms.count


class _RunsCode:
    """What a crafted pickle does: unpickling it creates a file."""

    def __init__(self, marker: pathlib.Path):
        self.marker = marker

    def __reduce__(self):
        return pathlib.Path.touch, (self.marker,)


def test_a_pickle_in_a_checkpoint_folder_is_not_loaded_without_allow_pickle(tmp_path):
    model = SiLRI("MlpPolicy", _normalised_pendulum(), learning_starts=5, seed=0)
    model.learn(30, callback=HILCheckpointCallback(str(tmp_path / "ckpt"), save_freq=30))
    (folder,) = (tmp_path / "ckpt").glob("step_*")
    # An older checkpoint's form, written by someone else: the statistics as a pickle that runs code.
    (folder / "vecnormalize.npz").unlink()
    marker = tmp_path / "ran"
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps(_RunsCode(marker)))
    resumed = SiLRI("MlpPolicy", _normalised_pendulum(), learning_starts=5, seed=1)
    with pytest.raises(ValueError, match=r"vecnormalize\.pkl is a pickle, which runs whatever code .* allow_pickle=True"):
        resumed.learn(35, callback=HILCheckpointCallback(str(tmp_path / "ckpt"), save_freq=1000, resume=True))
    assert not marker.exists()
    # With allow_pickle the caller vouches for the folder: the pickle is loaded (and here runs its code).
    with pytest.raises(AttributeError):
        load_model_checkpoint(resumed, str(folder), allow_pickle=True)
    assert marker.exists()


def _takeovers_env() -> gym.Env:
    from conftest import ScheduledCopilot
    from silri_envs.wrappers import InterventionWrapper

    return InterventionWrapper(gym.make("Pendulum-v1", max_episode_steps=20), ScheduledCopilot(set(range(5)), np.ones(1)))


def test_sb3s_own_resume_recipe_keeps_the_humans_data(tmp_path):
    from stable_baselines3.common.callbacks import CheckpointCallback

    model = SiLRI("MlpPolicy", _takeovers_env(), learning_starts=10, seed=0)
    model.learn(60, callback=CheckpointCallback(60, str(tmp_path), save_replay_buffer=True))
    assert model.intervention_buffer.size() == 15  # 3 episodes, the copilot's first 5 steps of each
    weights, buffer = tmp_path / "rl_model_60_steps.zip", tmp_path / "rl_model_replay_buffer_60_steps.pkl"
    loaded = SiLRI.load(weights, env=_takeovers_env())
    loaded.load_replay_buffer(buffer)
    # SB3's CheckpointCallback saves in its step callback, before SB3 stores that step: D_R has 59 of the 60.
    assert loaded.intervention_buffer.size() == 15 and loaded.replay_buffer.size() == 59
    np.testing.assert_array_equal(loaded.intervention_buffer.actions[:15], model.intervention_buffer.actions[:15])
    # Without the file beside it (an older save), the empty D_I is said, not silent.
    (tmp_path / "rl_model_replay_buffer_60_steps.intervention.npz").unlink()
    fresh = SiLRI.load(weights, env=_takeovers_env())
    with pytest.warns(UserWarning, match="D_I stays empty: no .*intervention.npz beside .* 15 intervened"):
        fresh.load_replay_buffer(buffer)


def test_an_action_space_that_is_not_a_vector_is_refused_at_construction():
    class MatrixActions(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (3,))
        action_space = gym.spaces.Box(-1, 1, (2, 2))

    with pytest.raises(ValueError, match=r"must be a 1-D Box .* got shape \(2, 2\)"):
        SiLRI("MlpPolicy", MatrixActions())


@pytest.mark.parametrize("missing", ["replay_buffer.npz", "model_state.json"])
def test_an_incomplete_checkpoint_names_the_missing_file(tmp_path, missing):
    model = SiLRI("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=10), learning_starts=5, seed=0)
    model.learn(20, callback=HILCheckpointCallback(str(tmp_path / "ckpt"), save_freq=20))
    (folder,) = (tmp_path / "ckpt").glob("step_*")
    (folder / missing).unlink()
    resumed = SiLRI("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=10), learning_starts=5, seed=1)
    with pytest.raises(FileNotFoundError, match=rf"has no {missing.replace('.', '[.]')}: the checkpoint is incomplete"):
        load_model_checkpoint(resumed, str(folder))


def test_a_checkpoint_folder_belongs_to_one_run(tmp_path):
    import json
    import subprocess
    import sys

    from sb3_silri import HGDAgger

    folder = tmp_path / "ckpt"

    def pendulum_model(algorithm=SiLRI, seed: int = 0):
        return algorithm("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=10), learning_starts=5, seed=seed)

    pendulum_model().learn(20, callback=HILCheckpointCallback(str(folder), save_freq=20))
    assert json.loads((folder / "run.json").read_text())["algorithm"] == "SiLRI"
    assert not (folder / "run.lock").exists()  # released when training ended
    before = (folder / "latest.json").read_text()
    # A second run into the folder without resume: refused, the first run's checkpoints untouched.
    with pytest.raises(FileExistsError, match=r"holds another run's checkpoints \(the latest step_000000020\): add --resume"):
        pendulum_model(seed=1).learn(20, callback=HILCheckpointCallback(str(folder), save_freq=20))
    assert (folder / "latest.json").read_text() == before and sorted(p.name for p in folder.glob("step_*")) == [
        "step_000000020"
    ]
    # Another algorithm cannot resume it.
    with pytest.raises(FileExistsError, match="holds a SiLRI run, this one is HGDAgger"):
        pendulum_model(HGDAgger).learn(25, callback=HILCheckpointCallback(str(folder), save_freq=20, resume=True))
    # A live process writing into it (a real one: its pid in the lock) stops even a resume.
    writer = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        (folder / "run.lock").write_text(str(writer.pid))
        with pytest.raises(FileExistsError, match=rf"another run \(process {writer.pid}\) is writing checkpoints"):
            pendulum_model(seed=2).learn(25, callback=HILCheckpointCallback(str(folder), save_freq=20, resume=True))
    finally:
        writer.kill()
        writer.wait()
    # Its lock is stale once it has ended: the resume takes the folder over and continues the run.
    resumed = pendulum_model(seed=2)
    resumed.learn(25, callback=HILCheckpointCallback(str(folder), save_freq=20, resume=True))
    assert resumed.num_timesteps == 25
