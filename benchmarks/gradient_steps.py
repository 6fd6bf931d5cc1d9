"""Learner updates per second of every algorithm and of SB3's TD3, the package's reference path beside its current one.

Two worker processes hold the same models: one imports the package from a reference tree (a git commit, checked
out as a worktree; by default 57b5380, the last commit before the fast path of issue 27), the other from this tree.
Both get the same env (FetchReach-v4, state observations), the same [256, 256] networks, the same batches
(256 transitions; the HIL methods 128 from D_R + 128 from D_I) and filled buffers; only ``train()`` is timed, and
the two trees and the algorithms alternate round by round, so that machine noise hits every cell alike.

Units: a learner step is what one ``train(1)`` does (SiLRI, ConRFT and HIL-SERL: 2 critic updates, 1 actor update,
SiLRI's λ update; HG-DAgger: 1 cloning update). TD3 runs with ``policy_delay=2``, so that two of its gradient steps
do the same 2 critic + 1 actor updates: its rate is given per 2 gradient steps. "SiLRI, TD3's networks" is SiLRI
with TD3's plain ReLU MLPs (no LayerNorm), the like-for-like pair.

    python benchmarks/gradient_steps.py --threads 1 --output benchmarks/results/gradient_steps_issue27_1thread.json
"""

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

REFERENCE_COMMIT = "57b5380"
ROOT = pathlib.Path(__file__).resolve().parents[1]
#: Each timed model: its algorithm, its arguments beside the shared ones, and gradient steps per learner step.
MODELS = {
    "TD3": ("TD3", {"policy_delay": 2, "batch_size": 256}, 2),
    "SiLRI, TD3's networks": ("SiLRI", {"policy_kwargs": {"layer_norm": False, "activation_fn": "relu"}}, 1),
    "SiLRI": ("SiLRI", {}, 1),
    "HIL-SERL": ("HILSERL", {}, 1),
    "HG-DAgger": ("HGDAgger", {}, 1),
    "ConRFT": ("ConRFT", {"offline_steps": 50}, 1),
}


def _build(name: str, device: str):
    import gymnasium as gym
    import torch as th
    from stable_baselines3 import TD3
    from stable_baselines3.common.logger import configure

    import sb3_silri
    import silri_envs  # noqa: F401  (registers the Fetch ids)
    from silri_envs.episodes import record_episodes
    from silri_envs.experts import FetchReachExpert
    from silri_envs.wrappers import SparseRewardWrapper

    def make_env() -> gym.Env:
        return SparseRewardWrapper(gym.make("FetchReach-v4"))

    class_name, kwargs, _ = MODELS[name]
    kwargs = json.loads(json.dumps(kwargs))
    policy_kwargs = {"net_arch": [256, 256], **kwargs.pop("policy_kwargs", {})}
    if policy_kwargs.get("activation_fn") == "relu":
        policy_kwargs["activation_fn"] = th.nn.ReLU
    common = dict(policy_kwargs=policy_kwargs, device=device, seed=0, learning_starts=1000)
    if class_name == "TD3":
        model = TD3("MultiInputPolicy", make_env(), **common, **kwargs)
    else:
        model = getattr(sb3_silri, class_name)(
            "MultiInputPolicy", make_env(), batch_size=128, intervention_batch_size=128, **common, **kwargs
        )
        model.add_demonstrations(record_episodes(make_env(), FetchReachExpert(gain=0.3), 20, seed=0))
    model.learn(1000)
    model.set_logger(configure(None, []))
    model.train(1, model.batch_size)  # β's and ConRFT's offline pre-training happen here, outside the timed rounds
    return model


def worker(threads: int, device: str) -> None:
    """Answer ``<model> <learner steps>`` lines on stdin with the seconds that many learner steps took."""
    import torch as th

    th.set_num_threads(threads)
    models = {name: _build(name, device) for name in MODELS}
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        name, _, steps = line.strip().rpartition(" ")
        model = models[name]
        gradient_steps = int(steps) * MODELS[name][2]
        started = time.perf_counter()
        model.train(gradient_steps, model.batch_size)
        print(json.dumps({"seconds": time.perf_counter() - started}), flush=True)


def _start(tree: pathlib.Path, threads: int, device: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": f"{tree}{os.pathsep}{tree / 'envs'}"}
    command = [
        sys.executable,
        str(pathlib.Path(__file__).resolve()),
        "--worker",
        "--threads",
        str(threads),
        "--device",
        device,
    ]
    process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=tree)
    return process


def _ask(process: subprocess.Popen, line: str | None = None) -> dict:
    if line is not None:
        process.stdin.write(line + "\n")
        process.stdin.flush()
    while True:
        answer = process.stdout.readline()
        if not answer:
            raise SystemExit(f"a benchmark worker ended (exit code {process.wait()}); its error is above")
        if answer.startswith("{"):
            return json.loads(answer)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="learner steps per timed round")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds per model and tree")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads of each worker")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--reference", default=REFERENCE_COMMIT, help="git commit of the reference path")
    parser.add_argument("--output", type=pathlib.Path, default=None, help="JSON results file")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.threads, args.device)
        return

    with tempfile.TemporaryDirectory() as scratch:
        reference_tree = pathlib.Path(scratch) / "reference"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(reference_tree), args.reference], check=True
        )
        try:
            trees = {"reference": reference_tree, "current": ROOT}
            workers = {label: _start(tree, args.threads, args.device) for label, tree in trees.items()}
            for process in workers.values():
                _ask(process)  # ready
            seconds: dict[str, dict[str, list[float]]] = {name: {label: [] for label in trees} for name in MODELS}
            for _ in range(args.rounds):
                for name in MODELS:
                    for label, process in workers.items():
                        seconds[name][label].append(_ask(process, f"{name} {args.steps}")["seconds"])
            for process in workers.values():
                process.stdin.close()
                process.wait()
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(reference_tree)], check=False)

    current_commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    rates = {
        name: {label: float(np.median([args.steps / s for s in values])) for label, values in per_tree.items()}
        for name, per_tree in seconds.items()
    }
    result = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {args.threads} torch thread(s), "
        f"{args.device}",
        "load_average_after": os.getloadavg(),
        "reference_commit": args.reference,
        "current_commit": current_commit.stdout.strip() + " (with uncommitted changes, if any)",
        "learner_steps_per_round": args.steps,
        "rounds": args.rounds,
        "learner_steps_per_s": rates,
        "speedup_over_reference": {name: rate["current"] / rate["reference"] for name, rate in rates.items()},
        "over_td3": {label: rates["SiLRI, TD3's networks"][label] / rates["TD3"][label] for label in ("reference", "current")},
        "seconds_per_round": seconds,
    }
    print(f"learner steps/s, median of {args.rounds} rounds of {args.steps} ({result['machine']}):")
    print(f"{'':24s} {'reference':>10s} {'current':>10s} {'speed-up':>9s}")
    for name, rate in rates.items():
        print(f"{name:24s} {rate['reference']:10.1f} {rate['current']:10.1f} {result['speedup_over_reference'][name]:8.2f}x")
    print(
        f"SiLRI / TD3 on TD3's networks: reference {result['over_td3']['reference']:.2f}, "
        f"current {result['over_td3']['current']:.2f}"
    )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
