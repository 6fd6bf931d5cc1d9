"""What the split's critic dropout costs per learner step: each method with and without it, timed side by side.

    python benchmarks/dropout_cost.py --output benchmarks/results/dropout_cost.json

SiLRI as released and HIL-SERL on FetchPickAndPlace's spaces ([256, 256] networks, batches of 128 from D_R + 128 from
D_I, D_R and D_I filled from the simulated human), each once with its class's default policy (LayerNorm and SiLU, as
its zoo config) and once with the split's default ``critic_dropout=0.01``
(:data:`sb3_silri.distributed.launch.SPLIT_DEFAULTS`), built from the same seed. Rounds alternate the four models, so
that machine noise falls on all alike; the result is each model's median learner steps per second and the dropout
model's rate over its plain twin's.
"""

import argparse
import json
import os
import pathlib
import platform
import time

import numpy as np
import torch as th
from health_cost import filled_model  # benchmarks/ is the script's own folder, first on sys.path

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps-per-round", type=int, default=100, help="learner steps per timed round")
    parser.add_argument("--fill", type=int, default=2_000, help="env steps collected into D_R (and D_I) first")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", type=pathlib.Path, default=ROOT / "benchmarks" / "results" / "dropout_cost.json")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    from sb3_silri import HILSERL, SiLRI
    from sb3_silri.distributed.launch import SPLIT_DEFAULTS

    methods = {"SiLRI": (SiLRI, "silri"), "HIL-SERL": (HILSERL, "hil_serl")}
    models = {}
    for name, (algorithm, algo) in methods.items():
        split = SPLIT_DEFAULTS[algo].policy_kwargs
        for variant, extra in (("plain", {}), ("dropout", split)):
            models[name, variant] = filled_model(algorithm, args.fill, seed=0, policy_kwargs={"net_arch": [256, 256], **extra})
    for model in models.values():
        model.train(5, model.batch_size)  # warm-up: the first call builds kernels and pre-trains SiLRI's β and actor
    seconds: dict[tuple[str, str], list[float]] = {key: [] for key in models}
    for _ in range(args.rounds):
        for key, model in models.items():
            started = time.perf_counter()
            model.train(args.steps_per_round, model.batch_size)
            seconds[key].append(time.perf_counter() - started)
    rates = {key: float(np.median([args.steps_per_round / s for s in values])) for key, values in seconds.items()}
    results = {
        name: {
            "plain_learner_steps_per_s": rates[name, "plain"],
            "dropout_learner_steps_per_s": rates[name, "dropout"],
            "dropout_over_plain": rates[name, "dropout"] / rates[name, "plain"],
        }
        for name in methods
    }
    report = {
        "command": "python benchmarks/dropout_cost.py "
        + " ".join(f"--{key.replace('_', '-')} {value}" for key, value in vars(args).items() if key != "output"),
        "machine": {"processor": platform.processor() or platform.machine(), "cores": os.cpu_count(), "threads": args.threads},
        "load_average_after": os.getloadavg(),
        "results": results,
        "seconds_per_round": {f"{name}, {variant}": values for (name, variant), values in seconds.items()},
    }  # fmt: skip
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report["results"], indent=2))


if __name__ == "__main__":
    main()
