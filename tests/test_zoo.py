"""rl-zoo3's own train and enjoy, run through our launcher in subprocesses, on a tiny budget."""

import csv
import os
import subprocess
import sys

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

pytest.importorskip("rl_zoo3")


def _zoo(*args: str, cwd, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        [sys.executable, "-m", "sb3_silri.zoo", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_train_then_enjoy_fetch_reach(tmp_path):
    result = _zoo(
        "train", "--algo", "silri", "--env", "silri/FetchReach-v0", "-n", "300", "--eval-freq", "150",
        "--eval-episodes", "2", "--tensorboard-log", "tb", "-f", "logs", "--seed", "1", "--num-threads", "1",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "logs" / "silri" / "silri-FetchReach-v0_1"
    assert (run / "silri-FetchReach-v0.zip").is_file() and (run / "evaluations.npz").is_file()
    config = (run / "silri-FetchReach-v0" / "config.yml").read_text()
    assert "intervention_batch_size" in config and "HILMetricsCallback" in config

    tb_run = next((tmp_path / "tb" / "silri-FetchReach-v0").glob("SiLRI_*"))
    events = EventAccumulator(str(tb_run))
    events.Reload()
    assert {"hil/autonomous_success_10ep", "hil/intervention_ratio_10ep", "train/critic_loss", "eval/success_rate"} <= set(
        events.Tags()["scalars"]
    )
    with open(tb_run / "hil_metrics.csv") as file:
        rows = list(csv.DictReader(file))
    assert rows and int(rows[-1]["env_steps"]) <= 300
    assert float(rows[0]["intervention_ratio"]) == 1.0  # the SOP's first episodes are full interventions

    result = _zoo(
        "enjoy", "--algo", "silri", "--env", "silri/FetchReach-v0", "-f", "logs", "--no-render", "-n", "60", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Loading" in result.stdout and "silri-FetchReach-v0_1" in result.stdout
    assert "Success rate:" in result.stdout and "Episode Length" in result.stdout


def test_unknown_algorithm_and_env_fail_with_a_clear_message(tmp_path):
    result = _zoo("train", "--algo", "silrii", "--env", "silri/FetchReach-v0", cwd=tmp_path, timeout=120)
    assert result.returncode != 0 and "invalid choice: 'silrii'" in result.stderr
    result = _zoo("train", "--algo", "silri", "--env", "silri/FetchRech-v0", cwd=tmp_path, timeout=120)
    assert result.returncode != 0 and "silri/FetchReach-v0" in result.stderr  # the closest id is suggested
    result = _zoo("fly", cwd=tmp_path, timeout=120)
    assert result.returncode == 2 and "usage: sb3-silri-zoo" in result.stdout
