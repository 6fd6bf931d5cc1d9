"""The exported actor is model.predict(deterministic=True): ONNX through onnxruntime and TorchScript, on 1,000 real
observations, with the normaliser's scaling and the discrete gripper inside (issue 30)."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import silri_envs  # noqa: F401  (registers the Fetch ids)
from sb3_silri import HILSERL, HGDAgger, SiLRI
from sb3_silri.export import ExportableActor, export_onnx, export_torchscript
from silri_envs.episodes import record_episodes
from silri_envs.experts import FetchReachExpert

onnxruntime = pytest.importorskip("onnxruntime")

CASES = {
    "SiLRI, discrete gripper": (SiLRI, "FetchPickAndPlace-v4", {"discrete_gripper": True}),
    "HIL-SERL": (HILSERL, "FetchReach-v4", {}),
    "HG-DAgger": (HGDAgger, "FetchReach-v4", {}),
}


def _observations(env_id: str, n: int) -> dict[str, np.ndarray]:
    env = gym.make(env_id)
    rows, (obs, _) = [], env.reset(seed=0)
    for _ in range(n):
        rows.append(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    return {key: np.stack([row[key] for row in rows]) for key in rows[0]}


def _trained(algorithm, env_id: str, policy_kwargs: dict):
    venv = VecNormalize(DummyVecEnv([lambda: gym.make(env_id)]), norm_reward=False)
    model = algorithm(
        "MultiInputPolicy", venv, learning_starts=50, batch_size=32, intervention_batch_size=32, seed=0,
        policy_kwargs={"net_arch": [32, 32], **policy_kwargs},
    )  # fmt: skip
    if env_id == "FetchReach-v4":
        model.add_demonstrations(record_episodes(gym.make(env_id), FetchReachExpert(gain=0.3), 3, seed=0))
    else:  # the gripper head learns from D_I: demonstrations of random motion with a random gripper command
        env = gym.make(env_id)
        episode = {"observations": [], "actions": []}
        obs, _ = env.reset(seed=1)
        for _ in range(20):
            action = env.action_space.sample()
            action[-1] = np.sign(action[-1])
            episode["observations"].append(obs)
            episode["actions"].append(action)
            obs, *_ = env.step(action)
        episode["observations"].append(obs)
        model.add_demonstration(
            {k: np.stack([o[k] for o in episode["observations"]]) for k in obs},
            np.stack(episode["actions"]),
            np.zeros(20),
            np.zeros(20, dtype=bool),
            np.eye(1, 20, 19, dtype=bool)[0],
        )
    model.learn(150)
    return model


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_exported_actor_equals_predict_on_1000_observations(tmp_path, case):
    algorithm, env_id, policy_kwargs = CASES[case]
    model = _trained(algorithm, env_id, policy_kwargs)
    normalizer = model.get_vec_normalize_env()
    raw = _observations(env_id, 1000)
    expected, _ = model.predict(normalizer.normalize_obs(raw), deterministic=True)

    actor = export_onnx(model, str(tmp_path / "actor.onnx"), vec_normalize=normalizer)
    session = onnxruntime.InferenceSession(str(tmp_path / "actor.onnx"))
    assert [i.name for i in session.get_inputs()] == actor.keys == list(model.observation_space.spaces)
    (onnx_actions,) = session.run(None, {key: raw[key] for key in actor.keys})  # in the space's dtype (float64 here)
    np.testing.assert_allclose(onnx_actions, expected, atol=1e-5, rtol=0)

    export_torchscript(model, str(tmp_path / "actor.pt"), vec_normalize=normalizer)
    scripted = th.jit.load(str(tmp_path / "actor.pt"))
    with th.no_grad():
        script_actions = scripted(*[th.as_tensor(raw[key]) for key in actor.keys]).numpy()
    np.testing.assert_allclose(script_actions, expected, atol=1e-5, rtol=0)
    if policy_kwargs.get("discrete_gripper"):
        assert set(np.unique(onnx_actions[:, -1])) <= {-1.0, 1.0}  # the head's commands, not a continuous value


def test_export_refuses_an_observation_it_cannot_take():
    model = SiLRI("MultiInputPolicy", gym.make("FetchReach-v4"), learning_starts=10)
    model.observation_space = gym.spaces.Dict({"mode": gym.spaces.Discrete(3)})
    with pytest.raises(ValueError, match=r"export takes Box observations .* 'mode' is Discrete"):
        ExportableActor(model)
