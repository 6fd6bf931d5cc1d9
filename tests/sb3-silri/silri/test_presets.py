"""The one table of SiLRI presets (issue 28): each preset learns exactly what its spelling before the table learned
(``data/preset_traces.json``, written at c40f29b by ``data/make_preset_traces.py``), and every entry point reads it."""

import pathlib

import make_preset_traces
import pytest
from make_learner_traces import read_traces, trace_model

from sb3_silri.silri import SILRI_PRESETS, SiLRI, preset
from sb3_silri.zoo import ALGORITHMS
from sb3_silri.zoo.arguments import prepare_arguments
from sb3_silri.zoo.config import default_config

DATA = pathlib.Path(__file__).resolve().parents[2] / "data"

REFERENCE, SAME_MACHINE = read_traces(DATA / "preset_traces.json")


def test_every_preset_has_a_reference_trace():
    assert set(REFERENCE) == set(make_preset_traces.BEFORE) == {*SILRI_PRESETS, "no_rl"}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(make_preset_traces.AFTER))
def test_each_preset_learns_bit_identically_to_its_spelling_before_the_table(name):
    reference, new = REFERENCE[name], trace_model(*make_preset_traces.AFTER[name])
    # On another CPU or torch the kernels round differently (measured across two hosts: 2e-6 relative in a loss, 5e-6
    # in a weight's sum): there the runs must agree within that, here bit for bit.
    loss_tolerance, weight_tolerance = (0.0, 0.0) if SAME_MACHINE else (1e-5, 1e-4)
    assert new["weights"].keys() == reference["weights"].keys()
    for tensor, moments in reference["weights"].items():
        assert new["weights"][tensor] == pytest.approx(moments, rel=weight_tolerance, abs=0.0), tensor
    for old_step, new_step in zip(reference["steps"], new["steps"], strict=True):
        # "w/o BC" is λ ≡ 0 now, so its steps also log the constraint's statistics; nothing it logged before is gone.
        assert set(old_step) <= set(new_step)
        for key, value in old_step.items():
            assert new_step[key] == pytest.approx(value, rel=loss_tolerance, abs=0.0), key


def test_preset_merges_the_callers_kwargs_key_by_key():
    arguments = preset("printed", policy_kwargs=dict(net_arch=[32]), constraint_kwargs=dict(kappa=2.0), seed=3)
    assert arguments["policy_kwargs"] == dict(SILRI_PRESETS["printed"]["policy_kwargs"], net_arch=[32])
    assert arguments["constraint_kwargs"] == {"relaxation": 0.1, "kappa": 2.0}
    assert arguments["seed"] == 3 and "net_arch" not in SILRI_PRESETS["printed"]["policy_kwargs"]
    with pytest.raises(ValueError, match="no SiLRI preset 'fast'; the presets: released, printed"):
        preset("fast")


def test_the_zoo_builds_each_preset_from_silri_yml():
    for name, arguments in SILRI_PRESETS.items():
        algorithm = ALGORITHMS[f"silri_{name}"]
        assert issubclass(algorithm, SiLRI) and default_config(f"silri_{name}") == default_config("silri")
        model = algorithm("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]))
        assert model.constraint_name == arguments.get("constraint", "norm")
        assert model.lagrange_update_name == arguments.get("lagrange_update", "gradient")
        assert model.policy.net_arch == [8]
    printed = ALGORITHMS["silri_printed"]("MlpPolicy", "Pendulum-v1")
    assert (printed.constraint.relaxation, printed.target_update, printed.policy.layer_norm) == (0.1, "learner_step", False)


def test_preset_flag_is_the_aliased_algorithm():
    argv = prepare_arguments("train", ["--algo", "silri", "--preset", "printed", "--env", "Pendulum-v1"])
    assert argv[argv.index("--algo") + 1] == "silri_printed"
    assert argv[argv.index("--conf-file") + 1] == default_config("silri")
    with pytest.raises(SystemExit, match="no SiLRI preset 'fastest'"):
        prepare_arguments("train", ["--algo", "silri", "--preset", "fastest"])
    with pytest.raises(SystemExit, match="give --algo silri with it"):
        prepare_arguments("train", ["--algo", "hil_serl", "--preset", "printed"])


def test_an_isolation_run_keeps_its_piece_when_the_caller_gives_none():
    import gymnasium as gym

    env = gym.make("silri/FetchReach-v0", copilot_profile=None)
    model = ALGORITHMS["silri_released-squared_distance"]("MultiInputPolicy", env, constraint_kwargs=None)
    assert model.constraint_name == "squared" and model.constraint.relaxation == 0.1
