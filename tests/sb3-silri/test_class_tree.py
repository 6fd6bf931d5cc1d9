"""The algorithms' class tree (issue 16): each builds and saves only the networks it trains, on one shared base;
models saved when HG-DAgger and ConRFT were subclasses of SiLRI (with β and λ) still load."""

import pathlib

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_silri import SiLRI
from sb3_silri.common.intervention_td3 import InterventionTD3
from sb3_silri.conrft import ConRFT
from sb3_silri.hg_dagger import HGDAgger
from sb3_silri.hil_serl import HILSERL
from sb3_silri.silri.policies import SiLRIPolicy

DATA = pathlib.Path(__file__).parent / "data"


def networks(model) -> set[str]:
    return {name.split(".")[0] for name in model.policy.state_dict()}


@pytest.mark.parametrize(
    ("algorithm", "expected"),
    [
        (SiLRI, {"actor", "actor_target", "critic", "critic_target", "behavior", "lagrange"}),
        (ConRFT, {"actor", "actor_target", "critic", "critic_target"}),
        (HGDAgger, {"actor"}),
    ],
)
def test_each_algorithm_builds_only_the_networks_it_trains(algorithm, expected):
    model = algorithm("MlpPolicy", "Pendulum-v1", seed=0)
    assert isinstance(model, InterventionTD3)
    assert networks(model) == expected
    assert not isinstance(model.policy, SiLRIPolicy) or algorithm is SiLRI
    gripper = algorithm("MultiInputPolicy", gym.make("FetchReach-v4"), seed=0, policy_kwargs=dict(discrete_gripper=True))
    assert networks(gripper) == expected | {"gripper"}


def test_hil_serl_is_beside_the_td3_base_not_under_it():
    assert not issubclass(HILSERL, InterventionTD3)


@pytest.mark.parametrize(
    ("algorithm", "file", "kwargs"),
    [(HGDAgger, "hg_dagger_as_silri_subclass.zip", {}), (ConRFT, "conrft_as_silri_subclass.zip", {})],
)
def test_a_model_saved_as_a_silri_subclass_loads_without_beta_and_lambda_and_acts_the_same(algorithm, file, kwargs, tmp_path):
    # Saved by tests/sb3-silri/data/make_old_format_models.py at 0ea9543, when HGDAgger and ConRFT derived from SiLRI.
    old = algorithm.load(DATA / file, device="cpu", **kwargs)
    assert "behavior" not in networks(old) and "lagrange" not in networks(old)
    assert not isinstance(old.policy, SiLRIPolicy)
    observations = np.linspace(-1, 1, 30, dtype=np.float32).reshape(10, 3)
    actions, _ = old.predict(observations, deterministic=True)
    # What the model did when it was saved (the same script printed it): its first action, unscaled to [-2, 2].
    first = {"hg_dagger_as_silri_subclass.zip": 0.3806268, "conrft_as_silri_subclass.zip": 0.26129544}[file]
    assert actions[0, 0] == pytest.approx(2 * first, rel=1e-5)
    # It goes on learning, and what it saves now is the new format, which loads exactly.
    old.set_env(gym.make("Pendulum-v1", max_episode_steps=20))
    old.learn(30)
    old.save(tmp_path / "new")
    again = algorithm.load(tmp_path / "new", device="cpu")
    for key, value in old.policy.state_dict().items():
        assert th.equal(value, again.policy.state_dict()[key]), key
