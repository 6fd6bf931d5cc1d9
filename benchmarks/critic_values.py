"""Did a run's critic stay within the returns its task can pay? The learner's batch-mean Q against a return bound.

With a reward that pays at most ``R`` once and ends the episode (gym-hil's PandaPickCube: 1 at success; the Fetch
tasks' sparse reward: its success reward), no discounted return exceeds ``R``, so a batch-mean min-Q above it is the
critic overestimating: the actor then climbs values no episode earns. This reads each run's own learner scalar
(TensorBoard ``train/q_mean``: the actor update's min-Q at π's actions, which every method of the grid with a critic
logs) and its monitor's episode returns, and says per run whether, when and how far Q left the bound.

    python benchmarks/critic_values.py benchmarks/results/issue15_verdict/runs/*__PandaPickCube__* --return-bound 1 \\
        --output benchmarks/results/critic_values_PandaPickCube.json
"""

import argparse
import csv
import glob
import json
import pathlib

import numpy as np

from sb3_silri.analysis.metrics import read_learner_scalars


def episode_returns(run_folder: pathlib.Path) -> np.ndarray:
    """:return: Every episode's undiscounted return from the run's Monitor files (``logs/**/*.monitor.csv``)"""
    returns: list[float] = []
    for path in sorted(glob.glob(str(run_folder / "logs" / "**" / "*.monitor.csv"), recursive=True)):
        with open(path, newline="") as file:
            next(file)  # Monitor's first line is a JSON comment (t_start, env_id)
            returns.extend(float(row["r"]) for row in csv.DictReader(file))
    return np.array(returns)


def critic_summary(steps: np.ndarray, q_mean: np.ndarray, return_bound: float) -> dict[str, float | int | None]:
    """
    :param steps: Env steps of the logged values
    :param q_mean: The learner's batch-mean min-Q at those steps
    :param return_bound: The largest discounted return the task's reward allows
    :return: Peak Q and its env step, the first env step above the bound (None if never), the share of logged values
        above it, the last value, and the peak as a multiple of the bound
    """
    above = q_mean > return_bound
    peak = int(np.argmax(q_mean))
    return {
        "q_peak": float(q_mean[peak]),
        "q_peak_step": int(steps[peak]),
        "q_final": float(q_mean[-1]),
        "first_step_above_bound": int(steps[np.argmax(above)]) if above.any() else None,
        "share_above_bound": float(above.mean()),
        "peak_over_bound": float(q_mean[peak] / return_bound),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="run folders of run_grid.py (any method)")
    parser.add_argument(
        "--return-bound",
        type=float,
        required=True,
        help="largest discounted return the task's reward allows (1 for gym-hil's PandaPickCube)",
    )
    parser.add_argument("--output", type=pathlib.Path, required=True, help="JSON to write")
    args = parser.parse_args()
    if args.return_bound <= 0:
        raise SystemExit(f"--return-bound must be positive (a reward that pays at most it once), got {args.return_bound}")
    results = {}
    for folder in args.runs:
        try:
            scalars = read_learner_scalars(folder, {"q_mean": "train/q_mean"})
        except FileNotFoundError as error:
            raise SystemExit(f"{error}: pass run folders of run_grid.py (each with tb/ and logs/)") from None
        except KeyError:
            print(f"{folder.name}: no train/q_mean (no critic, as HG-DAgger, or no learner step logged): skipped", flush=True)
            continue
        summary = critic_summary(scalars["step"], scalars["q_mean"], args.return_bound)
        returns = episode_returns(folder)
        summary.update(
            return_bound=args.return_bound,
            n_logs=len(scalars["step"]),
            episodes=len(returns),
            largest_episode_return=float(returns.max()) if len(returns) else None,
        )
        results[folder.name] = summary
        crossed = summary["first_step_above_bound"]
        print(
            f"{folder.name}: Q peak {summary['q_peak']:.2f} ({summary['peak_over_bound']:.2f}× the bound) at "
            f"{summary['q_peak_step']} env steps, final {summary['q_final']:.2f}; "
            + (
                f"above the bound from {crossed} env steps, {summary['share_above_bound']:.0%} of logs"
                if crossed is not None
                else "never above the bound"
            )
            + f"; largest episode return {summary['largest_episode_return']}",
            flush=True,
        )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
