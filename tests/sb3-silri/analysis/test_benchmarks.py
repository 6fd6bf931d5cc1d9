"""The benchmark runner and summariser: the steps-to-90 % rule by hand, and the --quick grid end to end."""

import json
import os
import pathlib
import subprocess
import sys

import gymnasium as gym
import pytest
import torch as th

from sb3_silri.analysis import grid as run_grid
from sb3_silri.analysis import metrics, tables

ROOT = pathlib.Path(__file__).resolve().parents[3]


def episodes(successes: list[int], steps_per_episode: int = 10) -> list[dict]:
    return [
        dict(
            env_steps=(i + 1) * steps_per_episode,
            wall_clock_s=float(i + 1),
            autonomous_success=float(s),
            intervention_ratio=0.0,
            episode_length=steps_per_episode,
        )
        for i, s in enumerate(successes)
    ]


def test_steps_to_90_percent_needs_a_full_window():
    # The partial windows of episodes 1-9 are at 100 %, but the first full window (episode 10) is the first
    # that counts: 9 of 10.
    result = {"episodes": episodes([1] * 9 + [0] + [1] * 5)}
    assert metrics.time_to_target(result["episodes"]) == (100, 10.0)
    assert metrics.time_to_target(episodes([1, 0] * 10)) == (None, None)


def test_headline_ratio_counts_not_reached_as_slower_than_the_budget():
    reached_at_140 = {"episodes": episodes([0] * 5 + [1] * 10), "budget": 300}
    reached_at_240 = {"episodes": episodes([0] * 15 + [1] * 10), "budget": 300}
    never = {"episodes": episodes([0] * 30), "budget": 300}
    runs = {
        # SiLRI reaches 90 % at episode 14 (140 steps) in both seeds, HIL-SERL at 24 (240 steps).
        ("FetchPush", "silri", "unskilled"): [reached_at_140, reached_at_140],
        ("FetchPush", "hil_serl", "unskilled"): [reached_at_240, reached_at_240],
        # SiLRI: 1 of 3 seeds, so its median seed is beyond the budget; HIL-SERL: 2 of 3, median 240.
        ("FetchPickAndPlace", "silri", "unskilled"): [reached_at_140, never, never],
        ("FetchPickAndPlace", "hil_serl", "unskilled"): [reached_at_240, reached_at_240, never],
        ("FetchReach", "silri", "unskilled"): [never],
        ("FetchReach", "hil_serl", "unskilled"): [never],
    }
    lines = "\n".join(tables.headline(runs))
    assert "FetchPush: **0.58**" in lines
    assert "FetchPickAndPlace: **> 1.25**" in lines and "reached 1/3" in lines  # 300 / 240
    assert "FetchReach: not defined" in lines
    # FetchPush: of the 6 ways to split the four seeds, the observed one and its mirror are as extreme: p = 2/6.
    assert "SiLRI faster in 4 of 4 seed pairs, exact two-sided p = 0.33" in lines
    # FetchPickAndPlace: 140 beats 240, 240, never (3); never against never counts half (2 × 0.5): 4 of 9. Every split
    # of the midranks {1, 2.5, 2.5, 5, 5, 5} gives U in {9, 6.5, 5, 4, 2.5, 0}, none nearer the centre 4.5: p = 1.
    assert "SiLRI faster in 4 of 9 seed pairs, exact two-sided p = 1.00" in lines
    assert metrics.censored_median([100, None, 300]) == 300
    assert metrics.censored_median([100, None]) == float("inf")


def test_compute_and_old_against_new_cells_by_hand():
    def run(successes, critic, actor, pretrain=0, seconds=10.0):
        result = {"episodes": episodes(successes), "budget": 300, "robustness": {"without_disturbance": 0.5}}
        result["updates"] = dict(
            critic_updates=critic, actor_updates=actor, pretrain_updates=pretrain, learner_seconds=seconds
        )
        return result

    # 15 episodes of 10 steps: 150 env steps; 300 critic and 150 actor updates are 2.00 and 1.00 per env step
    new = [run([0] * 5 + [1] * 10, 300, 150, 500, 12.0), run([0] * 5 + [1] * 10, 300, 150, 500, 14.0)]
    assert tables.compute_cell(new) == "2.00 / 1.00 (+500) / 13 s"
    assert tables.compute_cell([{"episodes": episodes([1])}]) == "not recorded"
    old = {("FetchReach", "silri", "unskilled"): [run([0] * 15 + [1] * 10, 250, 250)]}
    lines = tables.changes_table({("FetchReach", "silri_released", "unskilled"): new}, old)
    # 140 / 240; both new seeds beat the old one (2 of 2 pairs). Of the 3 ways to split {140, 140, 240} into 2 and 1,
    # only the observed one lies as far from the centre (U = 2 against 0.5, 0.5): p = 1/3.
    row = "| FetchReach | silri_released | silri | 1 / 2 | 240 → 140 | 0.58 (faster in 2 of 2 pairs, p = 0.33) |"
    assert f"{row} 1.00 → 1.00 | 0.50 → 0.50 |" in lines
    never = [run([0] * 25, 250, 250)]
    lines = tables.changes_table({("FetchReach", "silri_released", "unskilled"): never}, old)
    # The new median never reached 90 % in 300 steps: new / old is above 300 / 240, and the old seed wins the pair.
    assert "| > 1.25 (faster in 0 of 1 pairs, p = 1.00) |" in "\n".join(lines)
    headline = "\n".join(
        tables.headline(
            {**old, ("FetchReach", "silri_released", "unskilled"): new, ("FetchReach", "hil_serl", "unskilled"): new}
        )
    )
    assert "FetchReach: **1.71**" in headline and "FetchReach, silri_released: **1.00**" in headline


@pytest.mark.slow
def test_quick_grid_runs_resumes_and_summarises(tmp_path):
    output = tmp_path / "grid"
    env = dict(os.environ, MUJOCO_GL="egl")
    command = [sys.executable, str(ROOT / "benchmarks" / "run_grid.py"), "--quick", "--output", str(output)]
    subprocess.run(command, check=True, env=env, timeout=900)
    results = sorted(path.name for path in output.glob("*.json"))
    assert results == [f"{m}__FetchReach__unskilled__seed0.json" for m in ("hg_dagger", "hil_serl", "silri")]
    for path in output.glob("*.json"):
        result = json.loads(path.read_text())
        assert result["episodes"][-1]["env_steps"] >= 400 - 50
        assert set(result["robustness"]) == {"without_disturbance", "with_disturbance"}
    again = subprocess.run(command, check=True, env=env, capture_output=True, text=True, timeout=300)
    assert again.stdout.count("skip ") == 3
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "summarize_grid.py"), str(output)], check=True, timeout=300)
    summary = (output / "summary.md").read_text()
    assert "| FetchReach | silri | 1 |" in summary and "### RQ2" in summary
    assert all((output / f"{name}_FetchReach.png").stat().st_size > 10_000 for name in ("rq1", "rq3", "rq4"))


@pytest.mark.slow
def test_pure_rl_reference_learns_fetch_reach(tmp_path):
    """TQC + HER with rl-zoo's FetchReach hyperparameters (``zoo_configs/tqc_her.yml``), no human, through the
    grid's own run: the reference row is a policy that learned, not a misconfigured one. Budget: 4,000 env
    steps, about a minute; the grid's 3 seeds gave 0.80-1.00 over 15 copilot-free trials."""

    run = run_grid.Run("tqc", "FetchReach", "none", seed=0, budget=4_000)
    message = run_grid.execute(run, tmp_path, trials=15, extra_params=[])
    assert message.startswith("done "), message
    result = json.loads((tmp_path / f"{run.name}.json").read_text())
    assert "reward_mode:'env'" in result["command"] and "copilot_profile:None" in result["command"]
    assert all(episode["intervention_ratio"] == 0.0 for episode in result["episodes"])
    assert result["robustness"]["without_disturbance"] >= 0.7


def test_every_variant_is_a_zoo_algorithm_built_from_the_preset_table():
    from sb3_silri.silri.presets import PRINTED_PIECES, SILRI_PRESETS
    from sb3_silri.zoo.algorithms import ALGORITHMS

    # No variant is written in the grid: every SiLRI method is a preset, or released with one printed piece back.
    assert {f"silri_{name}" for name in SILRI_PRESETS} | {f"silri_released-{p}" for p in PRINTED_PIECES} <= set(
        run_grid.METHODS
    )
    assert set(run_grid.METHODS) - set(run_grid.BASELINES) <= set(ALGORITHMS)
    run = run_grid.Run("silri_released-plain_mlp", "FetchReach", "unskilled", 0, 100)
    command = run_grid.train_command(run, pathlib.Path("/tmp/unused"), [])
    # The variant is the algorithm rl_zoo3 builds: no setting travels as a string for it to evaluate.
    assert command[command.index("--algo") + 1] == "silri_released-plain_mlp" and "-params" not in command
    env = gym.make("silri/FetchReach-v0", copilot_profile=None)
    config_policy = dict(net_arch=[256, 256])  # silri.yml's, merged under the piece's
    plain = ALGORITHMS["silri_released-plain_mlp"]("MultiInputPolicy", env, policy_kwargs=config_policy)
    assert plain.policy.layer_norm is False and plain.policy.activation_fn is th.nn.ReLU
    assert plain.policy.net_arch == [256, 256] and plain.policy.lagrange_output_init == "orthogonal"
    assert ALGORITHMS["silri_released-no_clip"]("MultiInputPolicy", env).max_grad_norm is None
    squared = ALGORITHMS["silri_released-squared_distance"]("MultiInputPolicy", env)
    assert squared.constraint_name == "squared" and squared.constraint.relaxation == 0.1
    bounded = ALGORITHMS["silri_spread_dual_ascent_bounded"]("MultiInputPolicy", env)
    assert bounded.constraint_kwargs["step_bound"] == 1.0 and bounded.lagrange_update_name == "dual_ascent"


def test_an_extra_callback_joins_the_configured_ones():
    from rl_zoo3.utils import StoreDict

    probe = {"sb3_silri.analysis.lagrange_probe.LagrangeProbe": {"states": "/s.npz", "output": "/o.npz", "every": 250}}
    command = run_grid.train_command(
        run_grid.Run("silri_spread_dual_ascent_bounded", "FetchPush", "unskilled", 0, 100),
        pathlib.Path("/tmp/u"),
        [],
        [probe],
    )
    # One -params: rl_zoo3 keeps only the last of several.
    assert command.count("-params") == 1
    namespace = type("N", (), {})()
    StoreDict(["-params"], "params", nargs="+")(None, namespace, command[command.index("-params") + 1 :])
    assert list(namespace.params) == ["callback"]
    # -params replaces the config's callback list, so the configured metrics and demonstrations come first.
    assert namespace.params["callback"] == [
        "sb3_silri.common.callbacks.HILMetricsCallback",
        {"silri_envs.callbacks.InitialDemonstrations": {"n_episodes": 20}},
        probe,
    ]


def test_run_names_read_back_and_a_foreign_name_is_refused():
    run = run_grid.Run("silri_released-no_clip", "FetchPickAndPlace", "skilled", 3, 20_000)
    assert run_grid.Run.parse(f"/some/folder/{run.name}", budget=20_000) == run
    with pytest.raises(ValueError, match="is not a grid run name"):
        run_grid.Run.parse("silri-FetchPush-v0_1")


def test_print_commands_lists_every_run_and_runs_nothing(tmp_path):
    command = [sys.executable, str(ROOT / "benchmarks" / "run_grid.py"), "--methods", "silri_released-no_clip", "hil_serl"]
    command += ["--tasks", "FetchReach", "--seeds", "0", "1", "--profiles", "unskilled", "--output", str(tmp_path / "g")]
    printed = subprocess.run([*command, "--print-commands"], check=True, capture_output=True, text=True, timeout=120)
    lines = [line for line in printed.stdout.splitlines() if "sb3_silri.zoo train" in line]
    assert len(lines) == 4 and sum("--algo silri_released-no_clip" in line for line in lines) == 2
    assert not (tmp_path / "g" / "runs").exists()


@pytest.mark.slow
def test_critic_values_reads_a_real_event_file_and_monitor_and_flags_q_above_the_bound(tmp_path):
    import gymnasium as gym
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor

    run = tmp_path / "silri__PandaPickCube__unskilled__seed0"
    # The learner's scalar as SB3's TensorBoard logger writes it: Q crosses the bound 1 at 300 env steps, peaks at 2.5.
    logger = configure(str(run / "tb" / "silri-PandaPickCube-v0" / "SiLRI_1"), ["tensorboard"])
    for step, value in [(100, 0.2), (200, 0.9), (300, 1.6), (400, 2.5), (500, 0.8)]:
        logger.record("train/q_mean", value)
        logger.dump(step)
    logger.close()
    (run / "logs").mkdir()
    env = Monitor(gym.make("Pendulum-v1", max_episode_steps=5), str(run / "logs" / "0"))
    env.reset(seed=0)
    for _ in range(10):  # two 5-step episodes
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    env.close()
    no_critic = tmp_path / "hg_dagger__PandaPickCube__unskilled__seed0"
    logger = configure(str(no_critic / "tb" / "x" / "HGDAgger_1"), ["tensorboard"])
    logger.record("train/bc_loss", 0.1)
    logger.dump(100)
    logger.close()

    output = tmp_path / "critic.json"
    command = [sys.executable, str(ROOT / "benchmarks" / "critic_values.py"), str(run), str(no_critic)]
    printed = subprocess.run(
        [*command, "--return-bound", "1", "--output", str(output)], check=True, capture_output=True, text=True, timeout=120
    ).stdout
    assert "hg_dagger__PandaPickCube__unskilled__seed0: no train/q_mean" in printed
    result = json.loads(output.read_text())
    assert list(result) == [run.name]
    summary = result[run.name]
    assert (summary["q_peak"], summary["q_peak_step"], summary["q_final"]) == pytest.approx((2.5, 400, 0.8))
    assert summary["first_step_above_bound"] == 300 and summary["share_above_bound"] == pytest.approx(2 / 5)
    assert summary["episodes"] == 2 and summary["largest_episode_return"] < 0  # Pendulum's reward is never positive
    # With a bound above every value the critic never left it.
    subprocess.run([*command, "--return-bound", "3", "--output", str(output)], check=True, capture_output=True, timeout=120)
    assert json.loads(output.read_text())[run.name]["first_step_above_bound"] is None
    refused = subprocess.run([*command, "--return-bound", "0", "--output", str(output)], capture_output=True, text=True)
    assert refused.returncode != 0 and "--return-bound must be positive" in refused.stderr
    (tmp_path / "not_a_run").mkdir()
    refused = subprocess.run(
        [*command[:2], str(tmp_path / "not_a_run"), "--return-bound", "1", "--output", str(output)],
        capture_output=True,
        text=True,
    )
    assert refused.returncode != 0 and "no TensorBoard event file" in refused.stderr and "Traceback" not in refused.stderr


@pytest.mark.slow
def test_compare_methods_cell_by_cell_from_two_folders(tmp_path):
    def write(folder: pathlib.Path, method: str, seed: int, successes: list[int]) -> None:
        folder.mkdir(exist_ok=True)
        steps = 10 * len(successes)
        updates = {"critic_updates": 2 * steps, "actor_updates": steps, "pretrain_updates": 0, "learner_seconds": 1.0}
        result = {
            "method": method,
            "task": "FetchPush",
            "profile": "unskilled",
            "seed": seed,
            "budget": 300,
            "episodes": episodes(successes),
            "robustness": {"with_disturbance": None, "without_disturbance": 0.5 + 0.1 * seed},
            "updates": updates,
        }
        (folder / f"{method}__FetchPush__unskilled__seed{seed}.json").write_text(json.dumps(result))

    # The method reaches 90 % at 140 and 150 env steps; the baseline (another folder) at 240 and never.
    write(tmp_path / "a", "silri_spread_dual_ascent", 0, [0] * 5 + [1] * 10)
    write(tmp_path / "a", "silri_spread_dual_ascent", 1, [0] * 6 + [1] * 10)
    write(tmp_path / "b", "hil_serl", 0, [0] * 15 + [1] * 10)
    write(tmp_path / "b", "hil_serl", 1, [0] * 30)
    output = tmp_path / "compare.json"
    script = str(ROOT / "benchmarks" / "compare_methods.py")
    command = [sys.executable, script, str(tmp_path / "a"), str(tmp_path / "b"), "--method", "silri_spread_dual_ascent"]
    subprocess.run([*command, "--against", "hil_serl", "conrft", "--output", str(output)], check=True, timeout=120)
    cell = json.loads(output.read_text())["FetchPush, unskilled"]
    assert cell["method"]["steps_to_90"] == [140, 150] and cell["method"]["censored_median"] == 145
    assert cell["method"]["trials_without_disturbance_median"] == pytest.approx(0.55)
    assert list(cell["against"]) == ["hil_serl"]  # no conrft runs: no row
    row = cell["against"]["hil_serl"]
    # HIL-SERL's median seed is beyond the budget: the ratio is a bound, 145 / 300.
    assert (row["ratio_relation"], row["ratio"]) == ("<", pytest.approx(145 / 300))
    # Both seeds faster than both of HIL-SERL's: 4 of 4 pairs, and 2 of the 6 splits are as extreme.
    assert (row["faster_pairs"], row["pairs"], row["rank_test_p"]) == (4, 4, pytest.approx(1 / 3))
    assert row["compute"].startswith("2.00 / 1.00 (+0)")
    refused = subprocess.run(
        [sys.executable, script, str(tmp_path / "b"), "--method", "silri", "--against", "hil_serl", "--output", str(output)],
        capture_output=True,
        text=True,
    )
    assert refused.returncode != 0 and "no runs of 'silri'" in refused.stderr and "hil_serl" in refused.stderr


def test_the_real_time_summary_finds_issue_27s_collapse_and_its_published_ratio(tmp_path):
    # The committed PandaPickCube cell (free-running, issue 27): docs/results.md reports SiLRI / HIL-SERL 0.11 in
    # minutes to 90 % (20 of 25 pairs, p = 0.15) and one collapse, SiLRI's seed 3 (90 % at 0.57 minutes, final 0.00).
    cell = ROOT / "benchmarks" / "results" / "real_time" / "PandaPickCube_unskilled"
    for path in [*cell.glob("silri__*.json"), *cell.glob("hil_serl__*.json")]:
        (tmp_path / path.name).write_bytes(path.read_bytes())
    script = ROOT / "benchmarks" / "real_time.py"
    subprocess.run([sys.executable, str(script), "--summarize", str(tmp_path)], check=True, timeout=300)
    summary = json.loads((tmp_path / "summary.json").read_text())
    silri, hil_serl = summary["methods"]["silri"], summary["methods"]["hil_serl"]
    assert dict(zip(silri["seeds"], silri["collapsed"], strict=True)) == {0: False, 1: False, 2: False, 3: True, 4: False}
    assert not any(hil_serl["collapsed"])
    assert all(steps is not None and steps > 1 for steps in silri["learner_steps_per_weight_load"])
    minutes = summary["silri_against"]["hil_serl"]["minutes"]
    assert round(minutes["ratio"], 2) == 0.11 and minutes["first_faster_pairs"] == 20 and round(minutes["p"], 2) == 0.15
    assert "learner steps / weight load" in (tmp_path / "runs.md").read_text()
