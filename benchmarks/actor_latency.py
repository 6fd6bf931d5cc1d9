"""The actor's control period while the learner trains on the same machine (Ray, local instance).

The actor steps ``silri/FetchReach-v0`` (SOP-gated unskilled human) at ``--hz`` for ``--steps`` steps with the
current SiLRI policy; the learner trains without pause in another process. Prints and writes the period
error (|measured period − 1/hz| within episodes: p50, p99, max; resets, the arm's homing motion, are timed
apart), the scheduling the OS granted the control loop, and the learner's updates per second.

    python benchmarks/actor_latency.py --hz 10 --steps 600 --realtime --output benchmarks/results/actor_latency.json
"""

import argparse
import functools
import json
import pathlib
import tempfile
import time

import numpy as np
import ray

from sb3_silri import SiLRI
from sb3_silri.distributed.ray_backend import init_local, model_factory, start_learner, start_robot_actor
from silri_envs import make_task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hz", type=float, default=10.0)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--output", type=pathlib.Path, default=None)
    parser.add_argument("--realtime", action="store_true", help="ask for SCHED_FIFO for the control loop")
    args = parser.parse_args()
    make_env = functools.partial(make_task, "FetchReach", copilot_profile="unskilled", gating="sop", copilot_seed=0)
    make_model = model_factory(SiLRI, policy="MultiInputPolicy", learning_starts=0, buffer_size=50_000, seed=0)
    init_local()
    env = make_env()
    with tempfile.TemporaryDirectory() as checkpoints:
        learner = start_learner(
            name="latency-learner",
            make_model=make_model,
            observation_space=env.observation_space,
            action_space=env.action_space,
            checkpoint_dir=checkpoints,
            checkpoint_every=10**9,
        )
        actor = start_robot_actor(
            "latency-learner",
            make_env=make_env,
            make_model=make_model,
            control_hz=args.hz,
            realtime_priority=args.realtime,
        )
        before = ray.get(learner.stats.remote())
        started = time.perf_counter()
        counters = ray.get(actor.run.remote(args.steps, seed=0))
        elapsed = time.perf_counter() - started
        after = ray.get(learner.stats.remote())
        report = ray.get(actor.report.remote())
    errors_ms = np.abs(np.array(report["periods"]) - 1.0 / args.hz) * 1000
    result = {
        "hz": args.hz,
        "steps": args.steps,
        "period_error_ms": {
            "p50": float(np.percentile(errors_ms, 50)),
            "p99": float(np.percentile(errors_ms, 99)),
            "max": float(errors_ms.max()),
        },
        "scheduling": report["scheduling"],
        "reset_s": {"p50": float(np.percentile(report["reset_seconds"], 50)), "max": float(max(report["reset_seconds"]))},
        "learner_updates_per_s": (after["n_updates"] - before["n_updates"]) / elapsed,
        "learner_updates": after["n_updates"],
        "actor_counters": counters,
        "parameter_versions_seen": report["version"],
    }
    print(json.dumps(result, indent=1))
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result, indent=2))
    ray.shutdown()


if __name__ == "__main__":
    main()
