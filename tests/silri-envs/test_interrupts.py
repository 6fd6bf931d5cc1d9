"""A person's run survives Ctrl-C and SIGTERM: real signals to real training subprocesses (issue 29)."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytest.importorskip("rl_zoo3")


def test_first_signal_asks_for_a_stop_and_the_second_exits_at_once():
    # A process that installs the handlers, signals itself once (it must go on and see the request), then twice.
    code = textwrap.dedent(
        """
        import os, signal, time
        from silri_envs import interrupts
        interrupts.install()
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.2)
        print("requested", interrupts.requested(), flush=True)
        try:
            interrupts.stop_if_requested()
        except KeyboardInterrupt as stop:  # what rl_zoo3 catches around learn()
            print("raised", type(stop).__name__, stop, flush=True)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)
        print("still running", flush=True)
        """
    )
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.splitlines() == [f"requested {int(signal.SIGTERM)}", "raised StopTraining stopped by SIGTERM"]
    assert result.returncode == 128 + signal.SIGINT and time.monotonic() - started < 5
    assert "SIGTERM: stopping after the current step with a checkpoint" in result.stderr


def test_restore_takes_the_signals_back_from_a_library_and_keeps_the_request():
    # What ray.init does: a handler of its own for SIGTERM, installed after ours.
    code = textwrap.dedent(
        """
        import os, signal, time
        from silri_envs import interrupts
        interrupts.install()
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)
        signal.signal(signal.SIGTERM, lambda signum, frame: os._exit(99))
        interrupts.restore()
        print("kept", interrupts.requested(), flush=True)
        os.kill(os.getpid(), signal.SIGTERM)  # the second signal, now ours again: exits at once with 128 + 15
        time.sleep(5)
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.splitlines() == [f"kept {int(signal.SIGINT)}"]
    assert result.returncode == 128 + signal.SIGTERM, result.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_training_with_a_final_checkpoint_of_every_step(tmp_path, stop_signal):
    command = [
        sys.executable, "-m", "sb3_silri.zoo", "train", "--algo", "hg_dagger", "--env", "silri/FetchReach-v0",
        "-n", "100000", "--eval-freq", "-1", "--tensorboard-log", "tb", "-f", "logs", "--checkpoint-dir", "ckpt",
        "--checkpoint-freq", "100000", "--num-threads", "1",
    ]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline:
        csvs = list((tmp_path / "tb").rglob("hil_metrics.csv"))
        if csvs and len(csvs[0].read_text().splitlines()) > 3:  # three episodes of online training
            break
        assert process.poll() is None, process.communicate()[1][-3000:]
        time.sleep(0.2)
    process.send_signal(stop_signal)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 128 + stop_signal, stderr[-3000:]
    last = stderr.strip().splitlines()[-1]
    pointer = json.loads((tmp_path / "ckpt" / "latest.json").read_text())
    steps = pointer["num_timesteps"]
    assert last == (
        f"sb3-silri-zoo train: stopped by {signal.Signals(stop_signal).name}: checkpoint at {steps:,} env steps in "
        f"ckpt/{pointer['checkpoint']}; continue with the same command and --resume"
    )
    # Every step the run took is in the checkpoint's D_R: the stop came after the last step was stored.
    with np.load(tmp_path / "ckpt" / pointer["checkpoint"] / "replay_buffer.npz", allow_pickle=False) as saved:
        assert len(saved["actions"]) == steps > 0
    history = json.loads((tmp_path / "ckpt" / pointer["checkpoint"] / "state.json").read_text())["history"]
    assert len(history) >= 3 and history[-1]["env_steps"] <= steps


@pytest.mark.slow
def test_ctrl_c_while_recording_keeps_the_complete_episodes(tmp_path, monkeypatch):
    import re

    minari = pytest.importorskip("minari")
    command = [
        sys.executable, "-m", "silri_envs.record", "--env-id", "silri/FetchReach-v0", "--episodes", "10000",
        "--dataset-id", "test/reach-interrupted-v0",
    ]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1", "MINARI_DATASETS_PATH": str(tmp_path)}
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(25)  # imports, then a few simulated-human episodes
    assert process.poll() is None, process.communicate()[1][-3000:]
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 128 + signal.SIGINT, stderr[-3000:]
    match = re.search(r"stopped by SIGINT: (\d+) complete episodes \((\d+) steps\) written into Minari dataset", stdout)
    assert match, stdout[-2000:]
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dataset = minari.load_dataset("test/reach-interrupted-v0")
    assert dataset.total_episodes == int(match.group(1)) > 0 and dataset.total_steps == int(match.group(2))
