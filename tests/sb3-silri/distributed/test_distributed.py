"""Actor and learner on a local Ray cluster: delivery, parameter updates, D_I contents, and a learner crash."""

import functools
import time

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from sb3_silri import SiLRI  # noqa: E402
from sb3_silri.distributed.ray_backend import init_local, model_factory, start_learner, start_robot_actor  # noqa: E402
from silri_envs import make_task  # noqa: E402

MAKE_ENV = functools.partial(make_task, "FetchReach", copilot_profile="unskilled", gating="distance", copilot_seed=0)
MAKE_MODEL = model_factory(SiLRI, policy="MultiInputPolicy", learning_starts=0, buffer_size=5_000, seed=0)


@pytest.fixture(scope="module")
def local_cluster():
    init_local(num_cpus=4)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_the_local_cluster_listens_on_loopback_only(local_cluster, tmp_path):
    import psutil

    learner = start("loopback-learner", tmp_path)  # a running learner: its worker process listens too
    ray_processes = {
        process.pid
        for process in psutil.process_iter(["cmdline"])
        if any(part in " ".join(process.info["cmdline"] or []) for part in ("raylet", "gcs_server", "ray::", "ray/_private"))
    }
    listening = {
        (connection.laddr.ip, connection.pid)
        for connection in psutil.net_connections(kind="inet")
        if connection.status == psutil.CONN_LISTEN and connection.pid in ray_processes
    }
    servers = {pid for _, pid in listening}
    # GCS, raylet and the learner's worker at least; each bound to an IPv4 or IPv4-mapped loopback address.
    assert len(servers) >= 3, listening
    assert all(ip in ("127.0.0.1", "::1", "::ffff:127.0.0.1") for ip, _ in listening), listening
    ray.kill(learner)


def start(name: str, checkpoint_dir, **kwargs):
    env = MAKE_ENV()
    return start_learner(
        name=name,
        make_model=MAKE_MODEL,
        observation_space=env.observation_space,
        action_space=env.action_space,
        checkpoint_dir=str(checkpoint_dir),
        **kwargs,
    )


def rows(observations) -> np.ndarray:
    return np.array([obs["observation"] for obs in observations])


def same_rows(first: np.ndarray, second: np.ndarray) -> bool:
    order = lambda array: array[np.lexsort(array.T[::-1])]  # noqa: E731
    return first.shape == second.shape and np.allclose(order(first), order(second))


NORMALIZE = {"norm_obs": True, "norm_reward": False}


@pytest.mark.slow
def test_transitions_parameters_and_interventions(local_cluster, tmp_path):
    learner = start("learner-delivery", tmp_path, checkpoint_every=100, normalize=NORMALIZE)
    actor = start_robot_actor(
        "learner-delivery",
        make_env=MAKE_ENV,
        make_model=MAKE_MODEL,
        control_hz=50,
        chunk_size=20,
        keep_log=True,
        normalize=NORMALIZE,
    )
    counters = ray.get(actor.run.remote(300, seed=0), timeout=600)
    report = ray.get(actor.report.remote())
    stats = ray.get(learner.stats.remote())
    assert counters["steps"] == counters["stored_transitions"] == stats["num_timesteps"] == stats["online_buffer"] == 300
    # D_I holds exactly the intervened steps, with the human's actions.
    buffers = ray.get(learner.buffers.remote())
    intervened = report["intervened"]
    assert 0 < intervened.sum() < 300 and stats["intervention_buffer"] == intervened.sum()
    sent = rows(report["observations"])
    assert same_rows(buffers["intervention"]["observations"]["observation"], sent[intervened])
    assert same_rows(buffers["online"]["observations"]["observation"], sent)
    scale = lambda actions: 2.0 * (actions + 1.0) / 2.0 - 1.0  # noqa: E731  (Fetch's action space is [-1, 1])
    assert same_rows(buffers["intervention"]["actions"], scale(report["actions"][intervened]))
    # The learner's normaliser follows exactly the observations it received.
    statistics = ray.get(learner.observation_statistics.remote())
    assert statistics["obs_rms/observation/count"] == pytest.approx(300, abs=1e-3)
    np.testing.assert_allclose(statistics["obs_rms/observation/mean"], sent.mean(axis=0), atol=1e-5)

    # The actor picks up newer policies while it runs. How many 300 steps see depends on the CPU the learner gets
    # (it never makes the actor wait; on loaded cores its β and actor pre-training fill those 6 s, and the actor
    # still runs the untrained version 0), so the actor runs on, 20 steps at a time, until it has loaded a second
    # one (each load is of a strictly newer version): a bound against a hang, not a speed test.
    deadline = time.monotonic() + 300
    while counters["parameter_updates"] < 2:
        assert time.monotonic() < deadline, "the actor never loaded a second policy from the learner"
        counters = ray.get(actor.run.remote(20), timeout=600)
    latest = ray.get(actor.report.remote())
    stats = ray.get(learner.stats.remote())
    delivered = stats["num_timesteps"]
    assert delivered == counters["steps"] and stats["n_updates"] > 0 and latest["version"] > 0
    version, _ = ray.get(learner.get_parameters.remote(-1))
    assert version >= latest["version"]
    # The actor really runs the learner's policy: its weights moved away from its own initialisation
    # to ones the learner published.
    fresh = MAKE_MODEL(MAKE_ENV()).policy.state_dict()
    assert any(not np.allclose(latest["policy_parameters"][k], fresh[k].numpy()) for k in fresh)
    # It scales its policy's input by the statistics that came with those parameters (RunningMeanStd starts at a
    # count of 1e-4; the learner had seen at least one chunk of 20 when it published).
    actor_count = latest["observation_statistics"]["obs_rms/observation/count"]
    assert 20 <= actor_count <= delivered + 1e-3 and latest["observation_statistics"]["obs_rms/observation/mean"].any()

    # A second robot actor dies mid-run: the learner keeps what it received, goes on training, and its
    # checkpoint holds all of it.
    ray.kill(actor)
    doomed = start_robot_actor(
        "learner-delivery",
        make_env=MAKE_ENV,
        make_model=MAKE_MODEL,
        actor_id="robot-2",
        control_hz=50,
        chunk_size=10,
        normalize=NORMALIZE,
    )
    doomed.run.remote(10_000, seed=5)
    deadline = time.monotonic() + 300
    while ray.get(learner.stats.remote())["num_timesteps"] < delivered + 40:
        assert time.monotonic() < deadline, "the second actor delivered nothing"
        time.sleep(0.2)
    ray.kill(doomed)
    time.sleep(1.0)
    before = ray.get(learner.stats.remote())
    time.sleep(3.0)
    after = ray.get(learner.stats.remote())
    assert after["online_buffer"] == before["online_buffer"] == after["num_timesteps"] >= delivered + 40
    assert after["n_updates"] > before["n_updates"], "the learner stopped training when the actor died"
    # The learner numbers each actor incarnation's chunks apart: robot-2's under its own stream.
    (stream,) = [key for key in after["delivered_chunks"] if key.startswith("robot-2@")]
    assert after["delivered_chunks"][stream] >= 4
    ray.get(learner.checkpoint.remote())
    saved_statistics = ray.get(learner.observation_statistics.remote())
    ray.kill(learner)
    resumed = start("learner-delivery", tmp_path, checkpoint_every=100, resume=True, normalize=NORMALIZE)
    assert ray.get(resumed.stats.remote())["online_buffer"] == after["online_buffer"]
    resumed_statistics = ray.get(resumed.observation_statistics.remote())
    for key, value in saved_statistics.items():
        np.testing.assert_array_equal(resumed_statistics[key], value)
    ray.kill(resumed)


@pytest.mark.slow
def test_learner_crash_loses_and_duplicates_nothing(local_cluster, tmp_path):
    learner = start("learner-crash", tmp_path, checkpoint_every=60)
    actor = start_robot_actor(
        "learner-crash",
        make_env=MAKE_ENV,
        make_model=MAKE_MODEL,
        control_hz=40,
        chunk_size=15,
        retry_period=0.2,
        keep_log=True,
    )
    running = actor.run.remote(400, seed=1)
    # A bound against a hang, not a speed test: the learner's first steps include β's and the actor's pre-training.
    deadline = time.monotonic() + 300
    while ray.get(learner.stats.remote())["num_timesteps"] < 150:
        assert time.monotonic() < deadline, "the learner received nothing"
        time.sleep(0.2)
    ray.kill(learner)
    time.sleep(1.0)  # the actor notices, ends its episode and holds
    # What the restarted learner resumes from: its last checkpoint (the actor resends the rest, and may be done
    # resending before the new learner first answers, on a loaded machine).
    import json

    resumed_at = json.loads((tmp_path / "latest.json").read_text())["num_timesteps"]
    restarted = start("learner-crash", tmp_path, checkpoint_every=60, resume=True)
    counters = ray.get(running, timeout=600)
    report = ray.get(actor.report.remote())
    stats = ray.get(restarted.stats.remote())
    assert counters["disconnects"] >= 1 and 0 < resumed_at < 400
    assert stats["num_timesteps"] == stats["online_buffer"] == counters["steps"] == 400
    sent = rows(report["observations"])
    buffers = ray.get(restarted.buffers.remote())
    assert same_rows(buffers["online"]["observations"]["observation"], sent)
    assert same_rows(buffers["intervention"]["observations"]["observation"], sent[report["intervened"]])
    ray.kill(actor)
    ray.kill(restarted)


def test_a_wrong_cluster_address_fails_fast_with_the_fix():
    import socket
    import time

    from sb3_silri.distributed.launch import main

    with socket.socket() as probe:  # a free loopback port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    started = time.monotonic()
    with pytest.raises(SystemExit, match=rf"no Ray head answers at 127\.0\.0\.1:{port} .*ray start --head --port {port}"):
        main(["--env", "silri/FetchReach-v0", "--checkpoint-dir", "unused", "--address", f"127.0.0.1:{port}"])
    assert time.monotonic() - started < 5
    with pytest.raises(SystemExit, match="is not host:port"):
        main(["--env", "silri/FetchReach-v0", "--checkpoint-dir", "unused", "--address", "my-server"])


def test_an_address_that_is_not_a_ray_head_fails_within_the_connect_timeout():
    import http.server
    import threading
    import time

    from sb3_silri.distributed.launch import main

    # A real web server on the port: it accepts the connection, so only the protocol can tell it from Ray's GCS.
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = server.server_address[1]
    started = time.monotonic()
    try:
        with pytest.raises(SystemExit, match=rf"127\.0\.0\.1:{port} is not a Ray head \(it answered '.+', not gRPC\)"):
            main(["--env", "silri/FetchReach-v0", "--checkpoint-dir", "unused", "--address", f"127.0.0.1:{port}",
                  "--connect-timeout", "2"])  # fmt: skip
    finally:
        server.shutdown()
        server.server_close()
    assert time.monotonic() - started < 5


def signal_the_launcher(tmp_path, stop_signal: str, delay: float) -> tuple[str, dict]:
    """
    Start the real launcher, send it a real signal ``delay`` seconds after its learner is up (the actor steps right
    after), and wait for its exit.

    :return: The line of its stop message and its final counters (its exit code checked)
    """
    import json
    import signal
    import subprocess
    import sys

    command = [
        sys.executable, "-m", "sb3_silri.distributed.launch", "--algo", "silri", "--env", "silri/FetchReach-v0",
        "--params", "buffer_size:5000", "--steps", "100000", "--checkpoint-every", "100000",
        "--checkpoint-dir", str(tmp_path / "run"),
    ]  # fmt: skip
    process = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in process.stdout:
            if "checkpoints in" in line:
                break
        time.sleep(delay)
        process.send_signal(getattr(signal, stop_signal))
        stdout, stderr = process.communicate(timeout=180)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + getattr(signal, stop_signal), stderr[-2000:]
    (line,) = [line for line in stderr.splitlines() if "stopped by" in line]
    counters = json.loads(stdout.strip().splitlines()[-1].split("sb3-silri-distributed: ", 1)[1])
    return line, counters


@pytest.mark.slow
@pytest.mark.parametrize("stop_signal", ["SIGTERM", "SIGINT"])
def test_a_signal_to_the_split_stops_it_with_every_step_checkpointed(tmp_path, stop_signal):
    """A real signal to the real launcher process (what docker stop / a scheduler / Ctrl-C send): the actor finishes
    its control step, the learner checkpoints every step sent, and the exit names what was saved."""
    import json
    import os

    line, counters = signal_the_launcher(tmp_path, stop_signal, delay=8)
    steps = int(line.split(" after ")[1].split(" env steps")[0])
    assert steps > 0 and f"stopped by {stop_signal}" in line and "--resume" in line
    assert counters["steps"] == counters["stored_transitions"] == steps
    latest = json.loads((tmp_path / "run" / "latest.json").read_text())
    assert latest["num_timesteps"] == steps  # every step the actor took is in the checkpoint
    assert os.path.isdir(tmp_path / "run" / latest["checkpoint"])


@pytest.mark.slow
def test_a_signal_while_the_split_starts_stops_it_before_its_first_step(tmp_path):
    """SIGTERM the moment the learner is up (the actor still being built): before, ray.init's own handler took it and
    the launcher died without its checkpoint or its message; now the control loop takes no step and exits as a stop."""
    line, counters = signal_the_launcher(tmp_path, "SIGTERM", delay=0)
    assert "stopped by SIGTERM after 0 env steps" in line and "--resume" in line
    assert counters["steps"] == counters["stored_transitions"] == 0


@pytest.mark.slow
def test_the_split_stopped_and_resumed_keeps_every_step_of_the_actors_and_the_human(tmp_path):
    """The issue's fault, with real signals to the real launcher: SIGTERM (and SIGKILL) then the documented --resume
    stored a fraction of the resumed session's steps. The soak's short form: the final checkpoint's D_R and D_I against
    a ledger of every env step the actors took."""
    import json
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[3]
    output = tmp_path / "soak.json"
    command = [
        sys.executable, str(root / "benchmarks" / "soak_split.py"), "--stops", "3", "--steps", "700",
        "--min-delay", "5", "--max-delay", "9", "--seed", "3", "--output", str(output),
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    result = json.loads(output.read_text())
    kinds = [event["kind"] for event in result["events"]]
    assert "learner SIGKILL" in kinds and sum(kind != "learner SIGKILL" for kind in kinds) == 3
    assert result["ledger_env_steps"] == result["d_r_rows"] == result["final_num_timesteps"] == 700
    assert result["d_i_rows"] == result["ledger_human_steps"] > 0
    assert result["history_numbered_once_in_order"] and len(result["streams"]) == result["attempts"]


@pytest.mark.slow
def test_two_robots_train_one_learner_at_once(local_cluster, tmp_path):
    """Several robots on one learner: two simulated actors with their own --actor-id run at the same time; the learner
    stores every step of both, numbers their chunks apart, and both run its published policy."""
    learner = start("two-robots", tmp_path, checkpoint_every=1_000)
    actors = [
        start_robot_actor("two-robots", make_env=MAKE_ENV, make_model=MAKE_MODEL, actor_id=name, control_hz=50, chunk_size=10)
        for name in ("robot-1", "robot-2")
    ]
    counters = ray.get([actor.run.remote(60, seed=seed) for seed, actor in enumerate(actors)], timeout=600)
    assert [counter["steps"] for counter in counters] == [60, 60]
    deadline = time.monotonic() + 120
    while (stats := ray.get(learner.stats.remote()))["num_timesteps"] < 120:
        assert time.monotonic() < deadline, f"the learner stored {stats['num_timesteps']} of the two robots' 120 steps"
        time.sleep(0.2)
    assert stats["num_timesteps"] == stats["online_buffer"] == 120
    streams = sorted(key.split("@")[0] for key in stats["delivered_chunks"])
    assert streams == ["robot-1", "robot-2"]
    for actor in actors:
        ray.kill(actor)
    ray.kill(learner)
