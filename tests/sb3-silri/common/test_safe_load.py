"""Files our code opens from a user's folder cannot run code: a model zip's weights are read as state dicts, and
rl_zoo3's VecNormalize pickle through stand-ins that only record (the zip's and pickle's crafted forms included)."""

import base64
import contextlib
import json
import os
import pickle
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import silri_envs  # noqa: F401
from sb3_silri import HILSERL, SiLRI
from sb3_silri.analysis.grid import Run, robustness
from sb3_silri.common.safe_load import load_weights_only
from sb3_silri.common.safe_pickle import load_vecnormalize


class Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def short_global(module: str, name: str) -> bytes:
    """Protocol 4's STACK_GLOBAL of ``module`` and ``name``."""
    return b"\x8c" + bytes([len(module)]) + module.encode() + b"\x8c" + bytes([len(name)]) + name.encode() + b"\x93"


def saved_model(algorithm, path, **policy_kwargs):
    env = gym.make("silri/FetchReach-v0", copilot_profile=None)
    model = algorithm("MultiInputPolicy", env, buffer_size=100, learning_starts=0, seed=0, policy_kwargs=policy_kwargs)
    # Weights that differ from a fresh build of the same seed.
    with th.no_grad():
        for parameter in model.policy.parameters():
            parameter.add_(0.01 * th.randn_like(parameter))
    model.num_timesteps = 1234
    model.save(path)
    return model, env


@pytest.mark.parametrize("algorithm", [SiLRI, HILSERL], ids=lambda a: a.__name__)
def test_a_model_read_without_pickle_acts_as_sb3s_load(algorithm, tmp_path):
    saved, env = saved_model(algorithm, tmp_path / "model.zip", net_arch=[32, 32], activation_fn=th.nn.Tanh)
    loaded = load_weights_only(algorithm, tmp_path / "model.zip", env)
    assert loaded.num_timesteps == 1234 and loaded.policy_kwargs["activation_fn"] is th.nn.Tanh
    reference = algorithm.load(tmp_path / "model.zip", device="cpu")
    observations = [env.observation_space.sample() for _ in range(20)]
    for obs in observations:
        expected, _ = reference.predict(obs, deterministic=True)
        np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], expected)
    for key, value in saved.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[key], value, rtol=0, atol=0)


def crafted_zip(source, target, replace):
    """The model zip with entries of its ``data`` JSON replaced."""
    with zipfile.ZipFile(source) as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(files["data"])
    data.update(replace)
    files["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as archive:
        for name, content in files.items():
            archive.writestr(name, content)


def test_a_crafted_model_zip_does_not_run_code(tmp_path):
    _, env = saved_model(SiLRI, tmp_path / "model.zip", net_arch=[32, 32])
    marker = tmp_path / "the_zip_ran"
    serialized = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    # Every pickled entry SB3's loader would unpickle, and a pickled policy_kwargs, carry the payload.
    crafted_zip(
        tmp_path / "model.zip",
        tmp_path / "crafted.zip",
        {
            key: {":type:": "<class 'object'>", ":serialized:": serialized}
            for key in ("observation_space", "action_space", "lr_schedule", "action_noise", "policy_class")
        }
        | {"policy_kwargs": {":type:": "<class 'dict'>", ":serialized:": serialized, "net_arch": [32, 32]}},
    )
    load_weights_only(SiLRI, tmp_path / "crafted.zip", env)
    assert not marker.exists()
    with contextlib.suppress(Exception):  # what the analysis used before: SB3's loader runs the payload
        SiLRI.load(tmp_path / "crafted.zip")
    assert marker.exists()


def test_a_zip_naming_a_class_outside_the_model_packages_is_refused_in_one_line(tmp_path):
    _, env = saved_model(SiLRI, tmp_path / "model.zip", net_arch=[32, 32])
    policy_kwargs = {":type:": "<class 'dict'>", ":serialized:": "", "activation_fn": "<class 'subprocess.Popen'>"}
    crafted_zip(tmp_path / "model.zip", tmp_path / "crafted.zip", {"policy_kwargs": policy_kwargs})
    with pytest.raises(ValueError, match=r"names \"<class 'subprocess.Popen'>\", not a class of torch.nn"):
        load_weights_only(SiLRI, tmp_path / "crafted.zip", env)
    (tmp_path / "garbage.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"garbage.zip is not a model SB3 saved .*give the run's .zip"):
        load_weights_only(SiLRI, tmp_path / "garbage.zip", env)


def test_the_grid_analysis_reads_a_run_folder_without_unpickling(tmp_path):
    """robustness() evaluates a grid run's saved policy: with a crafted zip in the folder it evaluates it, and runs nothing."""
    run = Run("silri", "FetchReach", "unskilled", 0, 100)
    folder = tmp_path / run.name
    model_path = folder / "logs" / "silri" / "silri-FetchReach-v0_1" / "silri-FetchReach-v0.zip"
    model_path.parent.mkdir(parents=True)
    saved_model(SiLRI, tmp_path / "model.zip", net_arch=[32, 32])
    marker = tmp_path / "the_zip_ran"
    serialized = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    payload = {"action_noise": {":type:": "<class 'object'>", ":serialized:": serialized}}
    crafted_zip(tmp_path / "model.zip", model_path, payload)
    results, counts = robustness(run, folder, trials=1)
    assert not marker.exists()
    assert 0.0 <= results["without_disturbance"] <= 1.0 and counts["critic_updates"] == 0


def genuine_vecnormalize(path):
    env = VecNormalize(DummyVecEnv([lambda: gym.make("silri/FetchReach-v0", copilot_profile=None)]), norm_reward=False)
    env.reset()
    for _ in range(7):
        env.step(np.array([env.action_space.sample()]))
    env.observation_space.sample()  # the spaces' generators are pickled too
    env.save(str(path))
    return env


def test_the_statistics_come_back_from_a_genuine_pickle(tmp_path):
    env = genuine_vecnormalize(tmp_path / "vecnormalize.pkl")
    loaded = load_vecnormalize(tmp_path / "vecnormalize.pkl")
    assert not loaded.training and loaded.norm_obs and not loaded.norm_reward
    assert loaded.clip_obs == env.clip_obs and loaded.epsilon == env.epsilon
    for key, statistics in env.obs_rms.items():
        np.testing.assert_array_equal(loaded.obs_rms[key].mean, statistics.mean)
        np.testing.assert_array_equal(loaded.obs_rms[key].var, statistics.var)
        assert loaded.obs_rms[key].count == statistics.count
    obs = {key: value.astype(np.float64) for key, value in env.observation_space.sample().items()}
    for key, value in env.normalize_obs(obs).items():
        np.testing.assert_array_equal(loaded.normalize_obs(obs)[key], value)


@pytest.mark.parametrize(
    "module, name",
    [
        ("numpy.random._pickle", "np"),  # a whole module used to be admitted with "*"
        ("numpy", "ndarray.__class__"),  # a dotted name walks to another object
        ("numpy.random._pickle", "__builtins__.eval"),
        ("builtins", "eval"),
    ],
)
def test_a_crafted_pickle_is_refused_before_anything_runs(tmp_path, module, name):
    path = tmp_path / "vecnormalize.pkl"
    path.write_bytes(b"\x80\x04" + short_global(module, name) + b"\x8c\x07print(1)\x85R.")
    with pytest.raises(pickle.UnpicklingError, match=rf"asks for {module}\.{name}, which a VecNormalize's statistics"):
        load_vecnormalize(path)


def test_a_genuine_pickle_with_a_payload_inside_runs_nothing(tmp_path):
    """The payload where a statistic should be, and one appended behind the genuine pickle."""
    env = genuine_vecnormalize(tmp_path / "vecnormalize.pkl")
    marker = tmp_path / "the_pickle_ran"
    inside = tmp_path / "inside.pkl"
    env.clip_obs = Payload(marker)
    env.save(str(inside))
    with pytest.raises(pickle.UnpicklingError, match=r"asks for posix\.system"):
        load_vecnormalize(inside)
    appended = tmp_path / "appended.pkl"
    appended.write_bytes((tmp_path / "vecnormalize.pkl").read_bytes() + pickle.dumps(Payload(marker)))
    load_vecnormalize(appended)
    assert not marker.exists()
    (tmp_path / "cut.pkl").write_bytes((tmp_path / "vecnormalize.pkl").read_bytes()[:200])
    with pytest.raises(pickle.UnpicklingError, match=r"cut.pkl is not a readable pickle .* the run's statistics are damaged"):
        load_vecnormalize(tmp_path / "cut.pkl")
