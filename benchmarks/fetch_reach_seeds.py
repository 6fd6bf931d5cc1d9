"""SiLRI on FetchReach from 20 scripted demonstrations, across seeds: success every 1,000 env steps.

The setting of tests/sb3-silri/test_learning.py (paper hyperparameters, sparse reward, no interventions,
FetchReachExpert at gain 0.15), for other seeds and for any SiLRI argument override.

    python benchmarks/fetch_reach_seeds.py --seeds 0 1 2 --budget 6000 --output benchmarks/results/fetch_reach_seeds.json
    python benchmarks/fetch_reach_seeds.py --seeds 0 --silri-kwargs '{"policy_kwargs": {"lagrange_learning_rate": 3e-4}}'
"""

import argparse
import json
import pathlib
import time

import gymnasium as gym
import torch as th

import silri_envs  # noqa: F401
from sb3_silri import SiLRI
from silri_envs.episodes import record_episodes
from silri_envs.evaluation import success_rate
from silri_envs.experts import FetchReachExpert
from silri_envs.wrappers import SparseRewardWrapper


def make_env() -> gym.Env:
    return SparseRewardWrapper(gym.make("FetchReach-v4"))


def run(seed: int, budget: int, silri_kwargs: dict) -> list[dict]:
    model = SiLRI("MultiInputPolicy", make_env(), learning_starts=0, seed=seed, **silri_kwargs)
    model.add_demonstrations(record_episodes(make_env(), FetchReachExpert(gain=0.15), 20, seed=seed))
    history, start = [], time.perf_counter()
    while model.num_timesteps < budget:
        model.learn(1_000, reset_num_timesteps=False)
        history.append(
            {
                "env_steps": model.num_timesteps,
                "success": success_rate(model, make_env(), 30, seed=1_000),
                "wall_clock_s": time.perf_counter() - start,
            }
        )
        print(f"seed {seed}: {history[-1]}", flush=True)
    return history


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--budget", type=int, default=6_000)
    parser.add_argument("--silri-kwargs", type=json.loads, default={})
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    results = {seed: run(seed, args.budget, args.silri_kwargs) for seed in args.seeds}
    for seed, history in results.items():
        print(f"seed {seed}: " + ", ".join(f"{row['env_steps']}: {row['success']:.2f}" for row in history))
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps({"silri_kwargs": args.silri_kwargs, "runs": results}, indent=2))


if __name__ == "__main__":
    main()
