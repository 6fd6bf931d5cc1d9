"""What the learner's health probe costs, per learner step, beside the learner steps it is measured between.

    python benchmarks/health_cost.py --output benchmarks/results/health_cost.json

SiLRI as released and HIL-SERL on FetchPickAndPlace's spaces (state observations, [256, 256] networks, batches of
128 from D_R + 128 from D_I) with D_R and D_I filled from the simulated human. Rounds alternate: 50 learner steps (a
FetchPickAndPlace episode's worth at 1 learner step per env step, the split's per-episode measurement at that ratio)
then one probe, so machine noise falls on both alike. The result is the probe's seconds over those of the 50 learner
steps: its cost at 1 learner step per env step, and at 8 (400 learner steps per episode) one eighth of that.
"""

import argparse
import json
import os
import pathlib
import platform
import time

import numpy as np
import torch as th

ROOT = pathlib.Path(__file__).resolve().parents[1]


def filled_model(algorithm: type, steps: int, seed: int, policy_kwargs: dict | None = None) -> object:
    """:return: ``algorithm`` on FetchPickAndPlace with D_R (and D_I) filled by ``steps`` env steps, untrained"""
    import gymnasium as gym

    import silri_envs  # noqa: F401

    env = gym.make("silri/FetchPickAndPlace-v0", copilot_profile="unskilled", gating="sop", copilot_seed=seed)
    model = algorithm(
        "MultiInputPolicy", env, learning_starts=steps + 1, buffer_size=steps, seed=seed, policy_kwargs=policy_kwargs
    )
    model.learn(steps)  # only collects: learning starts after the budget
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--steps-per-round", type=int, default=50, help="learner steps between two probes")
    parser.add_argument("--fill", type=int, default=3_000, help="env steps collected into D_R (and D_I) first")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", type=pathlib.Path, default=ROOT / "benchmarks" / "results" / "health_cost.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    from sb3_silri import HILSERL, SiLRI
    from sb3_silri.common.health import HealthProbe

    results = {}
    models = {
        name: filled_model(algorithm, args.fill, seed=0) for name, algorithm in (("SiLRI", SiLRI), ("HIL-SERL", HILSERL))
    }
    probe = HealthProbe()
    timings: dict[str, dict[str, list[float]]] = {name: {"learner": [], "probe": []} for name in models}
    for model in models.values():
        model.train(5, model.batch_size)  # warm-up: the first call builds kernels and pre-trains SiLRI's β and actor
        probe.measure(model)
    for _ in range(args.rounds):
        for name, model in models.items():
            started = time.perf_counter()
            model.train(args.steps_per_round, model.batch_size)
            timings[name]["learner"].append(time.perf_counter() - started)
            started = time.perf_counter()
            probe.measure(model)
            timings[name]["probe"].append(time.perf_counter() - started)
    for name, timing in timings.items():
        learner = float(np.median(timing["learner"])) / args.steps_per_round
        measured = float(np.median(timing["probe"]))
        results[name] = {
            "learner_step_seconds": learner,
            "probe_seconds": measured,
            "probe_in_learner_steps": measured / learner,
            "cost_at_1_learner_step_per_env_step": measured / (learner * args.steps_per_round),
            "cost_at_8_learner_steps_per_env_step": measured / (learner * 8 * args.steps_per_round),
        }
    report = {
        "command": "python benchmarks/health_cost.py "
        + " ".join(f"--{key.replace('_', '-')} {value}" for key, value in vars(args).items() if key != "output"),
        "machine": {"processor": platform.processor() or platform.machine(), "cores": os.cpu_count(), "threads": args.threads},
        "results": results,
    }  # fmt: skip
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
