"""Steps per second of the raw gymnasium-robotics env against our full state-observation wrapper stack.

The stack is ``silri/<Task>-v0``: disturbance, workspace clip, sparse reward and the intervention wrapper
with the SOP-gated unskilled simulated human (whose scripted expert runs on every step). Both are stepped
with the same random actions, alternating in rounds.

    python benchmarks/wrapper_overhead.py --steps 2000 --output benchmarks/results/wrapper_overhead.json
"""

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import silri_envs  # noqa: F401


def steps_per_second(env: gym.Env, actions: np.ndarray) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    actions = np.random.default_rng(0).uniform(-1, 1, size=(args.steps, 4)).astype(np.float32)
    raw = gym.make(f"{args.task}-v4")
    stack = gym.make(f"silri/{args.task}-v0", disturbance=True, copilot_profile="unskilled", gating="sop", copilot_seed=0)
    rates: dict[str, list[float]] = {"raw": [], "stack": []}
    for _ in range(args.rounds):
        rates["raw"].append(steps_per_second(raw, actions))
        rates["stack"].append(steps_per_second(stack, actions))
    result = {
        "task": args.task,
        "raw_steps_per_s": float(np.median(rates["raw"])),
        "stack_steps_per_s": float(np.median(rates["stack"])),
        "rounds": rates,
    }
    result["stack_over_raw"] = result["stack_steps_per_s"] / result["raw_steps_per_s"]
    print(
        f"{args.task}: raw {result['raw_steps_per_s']:.0f} steps/s, wrapper stack {result['stack_steps_per_s']:.0f} "
        f"steps/s, ratio {result['stack_over_raw']:.2f}"
    )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
