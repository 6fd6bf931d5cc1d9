"""End to end on FetchPush: 20 unskilled demonstrations, then SiLRI with SOP-gated unskilled interventions.

Reports the autonomous success (evaluation episodes without any human step, deterministic policy) of the
policy fitted to the demonstrations alone (``--offline-steps`` learner steps on D_I, no env step) and then
every ``--eval-every`` env steps of human-in-the-loop training.

    python benchmarks/hil_push.py --budget 20000 --output benchmarks/results/hil_push.json
"""

import argparse
import json
import pathlib
import time

import gymnasium as gym
import torch as th
from stable_baselines3.common.logger import configure

import silri_envs  # noqa: F401
from sb3_silri import SiLRI
from silri_envs.copilots.simulated import SimulatedCopilot
from silri_envs.evaluation import success_rate
from silri_envs.record import record_demonstrations


def autonomous_success(model: SiLRI, task: str, episodes: int, seed: int) -> float:
    """The policy alone (no copilot in the env), deterministic actions."""
    return success_rate(model, gym.make(f"silri/{task}-v0", copilot_profile=None), episodes, seed)


def run(
    task: str,
    budget: int,
    offline_steps: int,
    eval_every: int,
    eval_episodes: int,
    seed: int,
    profile: str,
    silri_kwargs: dict,
) -> dict:
    th.manual_seed(seed)
    demo_env = gym.make(f"silri/{task}-v0", copilot=SimulatedCopilot(task, profile, "always", seed=seed))
    demonstrations = record_demonstrations(demo_env, n_episodes=20, seed=seed)
    env = gym.make(f"silri/{task}-v0", copilot_profile=profile, gating="sop", copilot_seed=seed + 1)
    model = SiLRI("MultiInputPolicy", env, learning_starts=0, seed=seed, **silri_kwargs)
    model.add_demonstrations(demonstrations)
    start = time.perf_counter()
    model.set_logger(configure(None, []))
    model.train(offline_steps, model.batch_size)  # D_R is empty: these steps use the demonstrations alone
    history = [{"env_steps": 0, "autonomous_success": autonomous_success(model, task, eval_episodes, 50_000)}]
    while model.num_timesteps < budget:
        model.learn(eval_every, reset_num_timesteps=False)
        history.append(
            {
                "env_steps": model.num_timesteps,
                "autonomous_success": autonomous_success(model, task, eval_episodes, 50_000),
                "intervention_buffer": model.intervention_buffer.size(),
                "behavior_updates": model.n_behavior_updates,
                "wall_clock_s": time.perf_counter() - start,
            }
        )
        print(history[-1], flush=True)
    return {
        "task": task,
        "profile": profile,
        "demonstration_steps": int(sum(len(e["actions"]) for e in demonstrations)),
        "offline_steps": offline_steps,
        "silri_kwargs": silri_kwargs,
        "history": history,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--profile", default="unskilled")
    parser.add_argument("--budget", type=int, default=20_000)
    parser.add_argument("--offline-steps", type=int, default=1_000)
    parser.add_argument("--eval-every", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--silri-kwargs", type=json.loads, default={}, help="JSON dict of SiLRI arguments")
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    result = run(
        args.task,
        args.budget,
        args.offline_steps,
        args.eval_every,
        args.eval_episodes,
        args.seed,
        args.profile,
        args.silri_kwargs,
    )
    print(json.dumps(result["history"], indent=1))
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
