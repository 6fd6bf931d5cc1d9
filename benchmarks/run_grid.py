"""Run the grid of the paper's comparison (:mod:`sb3_silri.analysis.grid`): methods × tasks × seeds × copilot profiles.

One JSON per run in ``--output``; runs whose JSON exists are skipped, so an interrupted grid resumes where it stopped.
``--workers`` runs go in parallel, one torch thread each.

    python benchmarks/run_grid.py --quick            # into runs/quick-grid
    python benchmarks/run_grid.py --tasks FetchPush FetchPickAndPlace --seeds 0 1 2 --budget 20000
    python benchmarks/run_grid.py --methods silri hil_serl --tasks FetchPickAndPlace --profiles unskilled \\
        --seeds 0 1 --budget 12000 --params gradient_steps:8 --output benchmarks/results/issue38_design/utd8
    python benchmarks/summarize_grid.py benchmarks/results/grid
"""

import argparse
import pathlib
from concurrent.futures import ThreadPoolExecutor

from sb3_silri.analysis.grid import METHODS, execute, grid, train_command


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--tasks", nargs="+", default=["FetchPush", "FetchPickAndPlace"])
    parser.add_argument("--profiles", nargs="+", default=["unskilled", "skilled"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--budget", type=int, default=20_000, help="env steps per run")
    parser.add_argument("--trials", type=int, default=15, help="robustness trials per trained policy")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--conrft-params", nargs="*", default=[], help="-params for ConRFT runs")
    parser.add_argument(
        "--params", nargs="*", default=[], help="-params for every run, e.g. gradient_steps:8 (give each its own --output)"
    )
    parser.add_argument(
        "--output", type=pathlib.Path, default=None, help="default: benchmarks/results/grid (--quick: runs/quick-grid)"
    )
    parser.add_argument(
        "--quick", action="store_true", help="a reduced grid (FetchReach, 3 methods, 1 seed, 400 steps) in minutes"
    )
    parser.add_argument("--print-commands", action="store_true", help="print each run's training command, run nothing")
    args = parser.parse_args()
    if args.quick:
        args.methods, args.tasks, args.profiles = ["silri", "hil_serl", "hg_dagger"], ["FetchReach"], ["unskilled"]
        args.seeds, args.budget, args.trials = [0], 400, 3
    if args.output is None:
        # The quick grid's runs are named like the full grid's: they must not land among its results.
        args.output = pathlib.Path("runs/quick-grid" if args.quick else "benchmarks/results/grid")
    runs = grid(args.methods, args.tasks, args.profiles, args.seeds, args.budget)
    if args.print_commands:
        for run in runs:
            print(" ".join(train_command(run, args.output / "runs" / run.name, args.conrft_params, params=args.params)))
        return
    args.output.mkdir(parents=True, exist_ok=True)
    print(f"{len(runs)} runs, {args.workers} at a time, results in {args.output}", flush=True)
    with ThreadPoolExecutor(args.workers) as pool:
        work = lambda run: execute(run, args.output, args.trials, args.conrft_params, params=args.params)  # noqa: E731
        for message in pool.map(work, runs):
            print(message, flush=True)


if __name__ == "__main__":
    main()
