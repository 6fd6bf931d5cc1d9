"""The split's launcher options that act before anything starts: --new-run, --demonstrations, --env-kwargs, the
learner cap and the split's policy defaults."""

import json
import math
import pathlib

import pytest

from sb3_silri.common.checkpoint_folder import RUN_IDENTITY, new_run_folder
from sb3_silri.distributed.launch import DEFAULT_SPLIT, arguments_parser, main, split_settings


def test_new_run_checkpoints_into_a_sub_folder_of_a_held_one(tmp_path):
    assert new_run_folder(str(tmp_path), "sb3-silri-distributed") == str(tmp_path)  # nothing held: the folder itself
    (tmp_path / RUN_IDENTITY).write_text(json.dumps({"run_id": "x"}))
    fresh = new_run_folder(str(tmp_path), "sb3-silri-distributed")
    assert fresh.startswith(str(tmp_path / "run-")) and not pathlib.Path(fresh).exists()


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--new-run", "--resume"], "--new-run starts a new run and --resume continues one"),
        (["--demonstrations", "{folder}"], "is a folder but not a LeRobotDataset (no meta/info.json)"),
        (["--env-kwargs", "hostname=1.2.3.4"], "is neither key:value nor a JSON object"),
    ],
)
def test_a_launch_that_cannot_run_is_one_line_before_anything_starts(tmp_path, capsys, arguments, message):
    (tmp_path / "not-a-dataset").mkdir()
    arguments = [argument.replace("{folder}", str(tmp_path / "not-a-dataset")) for argument in arguments]
    with pytest.raises(SystemExit) as stopped:
        main(["--env", "silri/FetchReach-v0", "--checkpoint-dir", str(tmp_path / "run"), *arguments])
    assert message in str(stopped.value)
    assert not (tmp_path / "run").exists()  # no learner, no checkpoint folder


def test_the_learner_cap_is_the_methods_unless_asked_and_none_runs_free():
    base = ["--env", "silri/FetchReach-v0", "--checkpoint-dir", "runs"]

    def parsed(*extra: str) -> float | None:
        return arguments_parser().parse_args([*base, *extra]).max_updates_per_transition

    assert parsed() is None and parsed("--max-updates-per-transition", "none") == math.inf
    assert parsed("--max-updates-per-transition", "8") == 8.0
    with pytest.raises(SystemExit):
        parsed("--max-updates-per-transition", "0")
    assert split_settings("silri", None, {})[0] == split_settings("hil_serl", None, {})[0] == 8.0
    unmeasured = split_settings("conrft", None, {})[0], split_settings("silri_printed", None, {})[0]
    assert unmeasured == (DEFAULT_SPLIT.learner_cap, DEFAULT_SPLIT.learner_cap) and DEFAULT_SPLIT.learner_cap == 2.0
    assert split_settings("silri", math.inf, {})[0] is None  # the Learner's "no bound"
    assert split_settings("hil_serl", 3.0, {})[0] == 3.0


def test_the_split_gives_silri_and_hil_serl_droqs_critic_dropout_unless_the_config_or_params_say_otherwise():
    config = {"policy_kwargs": {"net_arch": [256, 256]}, "batch_size": 128}
    _, kwargs = split_settings("silri", None, config)
    assert kwargs == {"policy_kwargs": {"critic_dropout": 0.01, "net_arch": [256, 256]}, "batch_size": 128}
    assert config == {"policy_kwargs": {"net_arch": [256, 256]}, "batch_size": 128}  # the caller's dict is not changed
    assert split_settings("hil_serl", None, {})[1] == {"policy_kwargs": {"critic_dropout": 0.01}}
    assert split_settings("hil_serl", None, {"policy_kwargs": {"critic_dropout": 0.0}})[1]["policy_kwargs"] == {
        "critic_dropout": 0.0
    }
    # DroQ's dropout sits before a LayerNorm: critics without one are left as they are, not refused.
    assert split_settings("silri", None, {"policy_kwargs": {"layer_norm": False}})[1]["policy_kwargs"] == {"layer_norm": False}
    assert split_settings("conrft", None, {"batch_size": 64})[1] == {"batch_size": 64}


@pytest.mark.parametrize("algo", ["silri", "hil_serl"])
def test_the_split_builds_critics_with_dropout_from_the_zoo_config(algo):
    import gymnasium as gym
    from torch import nn

    import silri_envs  # noqa: F401
    from sb3_silri.distributed.ray_backend import model_factory
    from sb3_silri.zoo.algorithms import ALGORITHMS
    from sb3_silri.zoo.config import default_config, read_config

    model_kwargs = read_config(default_config(algo), "silri/FetchReach-v0")[0]
    _, model_kwargs = split_settings(algo, None, {**model_kwargs, "buffer_size": 1, "intervention_buffer_size": 1})
    env = gym.make("silri/FetchReach-v0", copilot_profile=None)
    model = model_factory(ALGORITHMS[algo], seed=0, **model_kwargs)(env)
    rates = [module.p for module in model.critic.modules() if isinstance(module, nn.Dropout)]
    assert rates and set(rates) == {0.01}
    assert not any(isinstance(module, nn.Dropout) for module in model.actor.modules())
