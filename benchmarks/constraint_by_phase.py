"""Where SiLRI's constraint binds: β's σ, λ(s) and the slack of Eq. (3) per task phase, for trained runs.

For each SiLRI run of the grid (its zoo log folder holds the model and VecNormalize's statistics), the
run's own simulated human (its copilot profile) drives ``--episodes`` episodes of the run's task; at every state it visits the
script records the phase of the human's task (the scripted expert's phase), and, from the trained model,
β's mean standard deviation σ̄β(s), λ(s), ‖π(s) − μβ(s)‖² and the slack ‖π − μβ‖² − κσ̄β − c. A state
with positive slack is one where the constraint is violated and Eq. (11) raises λ(s).

    python benchmarks/constraint_by_phase.py benchmarks/results/grid/runs/silri__FetchPush__unskilled__seed* \\
        --output benchmarks/results/constraint_by_phase.json
"""

import argparse
import collections
import json
import pathlib
import pickle

import gymnasium as gym
import numpy as np
import torch as th

import silri_envs  # noqa: F401
from sb3_silri import SiLRI
from silri_envs.copilots.simulated import SimulatedCopilot


def run_folder_parts(run: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path, str, str]:
    """:return: The model file, the VecNormalize statistics, the task and the copilot profile of a grid run folder"""
    models = sorted(run.glob("logs/*/*/*.zip"))
    if not models:
        raise SystemExit(f"{run}: no trained model under logs/ (was the run finished?)")
    model = models[-1]
    statistics = model.with_suffix("") / "vecnormalize.pkl"
    _, task, profile, _ = run.name.split("__")
    return model, statistics, task, profile


@th.no_grad()
def constraint_by_phase(run: pathlib.Path, episodes: int, seed: int) -> dict[str, dict[str, float]]:
    """
    :param run: A grid run folder of SiLRI
    :param episodes: Episodes the human drives
    :param seed: Seed of the human and of the first reset
    :return: Per phase: states, mean σ̄β, λ, ‖π − μβ‖², slack, the fraction of states with positive slack,
        the mean λ over those states and the largest λ
    """
    model_path, statistics_path, task, profile = run_folder_parts(run)
    model = SiLRI.load(model_path, device="cpu")
    with open(statistics_path, "rb") as file:
        normalizer = pickle.load(file)
    copilot = SimulatedCopilot(task, profile, "always", seed=seed)
    env = gym.make(f"silri/{task}-v0", copilot=copilot)
    policy, kappa, relaxation = model.policy, model.kappa_value, model.constraint_relaxation
    rows: dict[str, list[tuple[float, float, float, float]]] = collections.defaultdict(list)
    idle = np.zeros(env.action_space.shape, dtype=np.float32)
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            tensor, _ = policy.obs_to_tensor(normalizer.normalize_obs(obs))
            mean, std = policy.behavior(tensor)
            actions = policy.actor(tensor)[:, : policy.n_continuous_actions]
            distance = float(((actions - mean) ** 2).sum())
            std_mean = float(std.mean())
            lagrange = float(policy.lagrange(tensor))
            rows[copilot.human.phase(obs)].append((std_mean, lagrange, distance, distance - kappa * std_mean - relaxation))
            obs, _, terminated, truncated, _ = env.step(idle)
            done = terminated or truncated
    env.close()
    summary = {}
    for phase, values in rows.items():
        table = np.array(values)
        summary[phase] = {
            "states": len(table),
            "behavior_std_mean": float(table[:, 0].mean()),
            "lagrange": float(table[:, 1].mean()),
            "bc_distance": float(table[:, 2].mean()),
            "constraint_slack": float(table[:, 3].mean()),
            "violated_fraction": float((table[:, 3] > 0).mean()),
            "lagrange_where_violated": float(table[table[:, 3] > 0, 1].mean()) if (table[:, 3] > 0).any() else None,
            "lagrange_max": float(table[:, 1].max()),
        }
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="grid run folders of SiLRI")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=90_000)
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    results = {}
    for run in args.runs:
        results[run.name] = constraint_by_phase(run, args.episodes, args.seed)
        print(f"{run.name}")
        for phase, stats in results[run.name].items():
            print(
                f"  {phase:>9}: {stats['states']:4d} states, σ̄β {stats['behavior_std_mean']:.3f}, λ {stats['lagrange']:.3f}, "
                f"‖π−μβ‖² {stats['bc_distance']:.3f}, slack {stats['constraint_slack']:+.3f}, "
                f"violated in {stats['violated_fraction']:.0%}"
            )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
