"""The algorithms' class tree (issues 16 and 28): each builds and saves only the networks it trains, on one shared base,
and no algorithm's package imports another's."""

import ast
import pathlib

import gymnasium as gym
import pytest

import sb3_silri
from sb3_silri import SiLRI
from sb3_silri.common.intervention_td3 import InterventionTD3
from sb3_silri.conrft import ConRFT
from sb3_silri.hg_dagger import HGDAgger
from sb3_silri.hil_serl import HILSERL
from sb3_silri.silri.policies import SiLRIPolicy

#: The package that is imported (the source tree, or an installed wheel).
PACKAGE = pathlib.Path(sb3_silri.__file__).parent
ALGORITHM_PACKAGES = ("silri", "hil_serl", "hg_dagger", "conrft")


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


@pytest.mark.parametrize("package", ALGORITHM_PACKAGES)
def test_no_algorithm_imports_another(package):
    # Shared losses and policies live in sb3_silri.common, below every algorithm: no import circle between them.
    others = {f"sb3_silri.{other}" for other in ALGORITHM_PACKAGES if other != package}
    paths = list((PACKAGE / package).glob("*.py"))
    assert paths, PACKAGE / package
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                assert not any(name == other or name.startswith(other + ".") for other in others), (
                    f"{path.name} imports {name}"
                )


def test_common_imports_no_algorithm():
    algorithms = tuple(f"sb3_silri.{package}" for package in ALGORITHM_PACKAGES)
    for path in (PACKAGE / "common").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith(algorithms), f"common/{path.name} imports {node.module}"
