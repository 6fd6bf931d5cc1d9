"""Soak: one training run stopped by SIGINT at random moments and resumed each time, then checked for lost or doubled data.

    python benchmarks/soak_interrupts.py                  # FetchReach, 10 interrupts, seed 0
    python benchmarks/soak_interrupts.py --interrupts 3 --steps 1500

Runs ``sb3-silri-zoo train --algo silri --env silri/FetchReach-v0`` as a real subprocess with a checkpoint folder,
sends SIGINT (what Ctrl-C sends) at moments drawn from a seeded generator, and starts it again with ``--resume``
after each stop, until the run has finished its budget. Each stop must exit with 130 and name its checkpoint. At the
end the last checkpoint must hold exactly: D_R rows = env steps of the budget, D_I rows = the human's executed steps
+ the demonstrations' steps (the counters the writer keeps), and every episode of the history once. Writes
``benchmarks/results/soak_interrupts.json``.
"""

import argparse
import itertools
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def train_command(folder: pathlib.Path, steps: int, seed: int, resume: bool) -> list[str]:
    command = [
        sys.executable, "-m", "sb3_silri.zoo", "train", "--algo", "silri", "--env", "silri/FetchReach-v0",
        "-n", str(steps), "--seed", str(seed), "--eval-freq", "-1", "--log-folder", str(folder / "logs"),
        "--checkpoint-dir", str(folder / "checkpoints"), "--checkpoint-freq", "500",
    ]  # fmt: skip
    return command + (["--resume"] if resume else [])


def buffer_rows(path: pathlib.Path) -> int:
    with np.load(path, allow_pickle=False) as saved:
        return len(saved["rewards"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interrupts", type=int, default=10)
    parser.add_argument("--steps", type=int, default=6_000, help="the run's env-step budget")
    parser.add_argument("--seed", type=int, default=0, help="the run's seed and the interrupt moments'")
    parser.add_argument("--min-delay", type=float, default=15.0, help="earliest interrupt, seconds after a (re)start")
    parser.add_argument("--max-delay", type=float, default=45.0)
    parser.add_argument("--output", type=pathlib.Path, default=ROOT / "benchmarks" / "results" / "soak_interrupts.json")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    folder = pathlib.Path(tempfile.mkdtemp(prefix="soak-"))
    environment = {**os.environ, "MUJOCO_GL": "egl"}
    stops, attempts, started = [], 0, time.time()
    finished = False
    while not finished:
        resume = attempts > 0
        attempts += 1
        process = subprocess.Popen(
            train_command(folder, args.steps, args.seed, resume), cwd=folder, env=environment,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        delay = float(rng.uniform(args.min_delay, args.max_delay)) if len(stops) < args.interrupts else None
        try:
            _, stderr = process.communicate(timeout=delay)
            finished = True
        except subprocess.TimeoutExpired:
            process.send_signal(signal.SIGINT)
            _, stderr = process.communicate(timeout=600)
        if process.returncode == 0 and finished:
            break
        finished = False
        lines = [line for line in stderr.splitlines() if "stopped by SIGINT" in line]
        if process.returncode != 128 + signal.SIGINT or not lines:
            raise SystemExit(f"attempt {attempts}: exit {process.returncode}, not a stop with a checkpoint:\n{stderr[-3000:]}")
        latest = json.loads((folder / "checkpoints" / "latest.json").read_text())
        stops.append(
            {"after_seconds": round(delay or 0.0, 1), "checkpoint_env_steps": latest["num_timesteps"], "line": lines[-1]}
        )
        print(f"stop {len(stops)}: {lines[-1]}", flush=True)
        if latest["num_timesteps"] >= args.steps:
            finished = True

    latest = json.loads((folder / "checkpoints" / "latest.json").read_text())
    checkpoint = folder / "checkpoints" / latest["checkpoint"]
    counters = json.loads((checkpoint / "model_state.json").read_text())
    state = json.loads((checkpoint / "state.json").read_text())
    online, interventions = buffer_rows(checkpoint / "replay_buffer.npz"), buffer_rows(checkpoint / "intervention_buffer.npz")
    human = counters["counters"]["n_intervened_transitions"]
    demonstrations = counters["counters"]["n_demonstration_transitions"]
    history = state["history"]
    numbered_once = [row["episode"] for row in history] == list(range(1, len(history) + 1))
    in_order = all(a["env_steps"] < b["env_steps"] for a, b in itertools.pairwise(history))
    result = {
        "command": " ".join(train_command(pathlib.Path("RUN"), args.steps, args.seed, False)),
        "interrupts": len(stops),
        "attempts": attempts,
        "stops": stops,
        "budget_env_steps": args.steps,
        "final_env_steps": counters["num_timesteps"],
        "d_r_rows": online,
        "d_i_rows": interventions,
        "human_steps": human,
        "demonstration_steps": demonstrations,
        "episodes_in_history": len(history),
        # An episode a stop cut short is in the buffers but not in the history (it never ended): these are bounds.
        "steps_of_complete_episodes": sum(int(row["episode_length"]) for row in history),
        "human_steps_of_complete_episodes": sum(int(row["intervention_steps"]) for row in history),
        "history_numbered_once_in_order": numbered_once and in_order,
        "d_r_equals_env_steps": online == counters["num_timesteps"] == args.steps,
        "d_i_equals_human_plus_demonstrations": interventions == human + demonstrations,
        "wall_seconds": round(time.time() - started, 1),
    }
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({key: value for key, value in result.items() if key != "stops"}, indent=2))
    if not (result["d_r_equals_env_steps"] and result["d_i_equals_human_plus_demonstrations"] and numbered_once and in_order):
        raise SystemExit("the soak lost or doubled data: see the JSON")


if __name__ == "__main__":
    main()
