"""Measure the simulated humans: success, episode length and action spread per task phase, per profile.

For every Fetch task and every profile (noiseless expert, skilled, unskilled) the simulated human drives
the registered task (sparse reward, success ends the episode, 50-step limit, workspace clip) for
``--episodes`` episodes. The spread of a phase is the standard deviation of the human's motion command
around the noiseless expert's in the same state, averaged over x, y, z (the paper's Fig. 1 shows the same
thing as entropy along a trajectory).

    python benchmarks/copilot_profiles.py --episodes 100 --output benchmarks/results/copilot_profiles
"""

import argparse
import json
import pathlib
from collections import defaultdict

import gymnasium as gym
import matplotlib
import numpy as np

import silri_envs  # noqa: F401
from silri_envs.copilots.simulated import PRECISION_PHASES, SimulatedCopilot
from silri_envs.fetch_tasks import TASKS

matplotlib.use("Agg")
import matplotlib.pyplot as plt

PROFILE_NAMES = ("noiseless", "skilled", "unskilled")


def measure(task: str, profile: str, episodes: int, seed: int) -> dict:
    copilot = SimulatedCopilot(task, profile, "always", seed=seed)
    env = gym.make(f"silri/{task}-v0", copilot=copilot)
    human = copilot.human
    deviations: dict[str, list[np.ndarray]] = defaultdict(list)
    successes, lengths = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, steps, info = False, 0, {}
        while not done:
            phase = human.phase(obs)
            expert = human.noiseless_action(obs)
            obs, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
            deviations[phase].append(info["intervene_action"][:3] - expert[:3])
            steps += 1
            done = terminated or truncated
        successes.append(bool(info["is_success"]))
        lengths.append(steps)
    spread = {
        phase: {"std": float(np.mean(np.std(np.stack(values), axis=0))), "steps": len(values)}
        for phase, values in deviations.items()
    }
    return {
        "task": task,
        "profile": profile,
        "episodes": episodes,
        "success_rate": float(np.mean(successes)),
        "mean_episode_length": float(np.mean(lengths)),
        "phase_spread": spread,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("benchmarks/results/copilot_profiles"))
    args = parser.parse_args()

    results = [measure(task, profile, args.episodes, args.seed) for task in args.tasks for profile in PROFILE_NAMES]
    lines = [
        "| task | profile | success | mean length | action spread per phase (std, action units) |",
        "|---|---|---|---|---|",
    ]
    for row in results:
        phases = ", ".join(
            f"{phase}{'*' if phase in PRECISION_PHASES else ''} {value['std']:.3f}"
            for phase, value in row["phase_spread"].items()
        )
        lines.append(
            f"| {row['task']} | {row['profile']} | {row['success_rate']:.2f} | {row['mean_episode_length']:.1f} | {phases} |"
        )
    table = "\n".join(lines) + "\n\n`*` precision phase. Episodes per row: " + str(args.episodes) + "\n"
    print(table)

    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "copilot_profiles.json").write_text(json.dumps(results, indent=2))
    (args.output / "copilot_profiles.md").write_text(table)
    figure, axes = plt.subplots(1, len(args.tasks), figsize=(5 * len(args.tasks), 3.8), squeeze=False)
    for axis, task in zip(axes[0], args.tasks, strict=True):
        rows = [row for row in results if row["task"] == task and row["profile"] != "noiseless"]
        phases = list(rows[0]["phase_spread"])
        width = 0.38
        for offset, row in enumerate(rows):
            values = [row["phase_spread"].get(phase, {"std": 0.0})["std"] for phase in phases]
            axis.bar(np.arange(len(phases)) + (offset - 0.5) * width, values, width, label=row["profile"])
        axis.set_xticks(np.arange(len(phases)), [f"{p}*" if p in PRECISION_PHASES else p for p in phases])
        axis.set_title(task)
        axis.set_ylabel("action spread around the expert (std)")
        axis.legend()
    figure.suptitle("Simulated humans: consistent in coarse motion, noisy in precision phases (*)")
    figure.tight_layout()
    figure.savefig(args.output / "copilot_profiles.png", dpi=110)
    print(f"wrote {args.output}/copilot_profiles.json, .md and .png")


if __name__ == "__main__":
    main()
