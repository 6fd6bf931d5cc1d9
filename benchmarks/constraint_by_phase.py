"""Where SiLRI's constraint binds: β's σ, λ(s) and the slack of Eq. (3) per task phase, for trained runs.

The command line of :mod:`sb3_silri.analysis.constraint` (what it measures is described there).

    python benchmarks/constraint_by_phase.py benchmarks/results/grid/runs/silri__FetchPush__unskilled__seed* \\
        --output benchmarks/results/constraint_by_phase.json
"""

import argparse
import json
import pathlib

import torch as th

from sb3_silri.analysis.constraint import constraint_by_phase, lambda_criteria


def number(value: float | None) -> str:
    """Three decimals, or "-" where nothing was measured (a 0.0 is a measurement, not a gap)."""
    return "-" if value is None else f"{value:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="grid run folders of SiLRI")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=90_000)
    parser.add_argument("--neighbours", type=int, default=5, help="nearest states compared for the label agreement")
    parser.add_argument(
        "--multiplier",
        choices=("network", "actor"),
        default="network",
        help="λ(s) itself, or the multiplier the actor uses (differs with a proportional_gain)",
    )
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    results = {}
    for run in args.runs:
        results[run.name] = constraint_by_phase(run, args.episodes, args.seed, args.neighbours, args.multiplier)
        print(f"{run.name}")
        for phase, stats in results[run.name].items():
            print(
                f"  {phase:>9}: {stats['states']:4d} states, σ̄β {stats['behavior_std_mean']:.3f}, λ {stats['lagrange']:.3f}, "
                f"distance {stats['bc_distance']:.3f}, slack {stats['constraint_slack']:+.3f}, "
                f"violated in {stats['violated_fraction']:.0%}, λ violated / satisfied "
                f"{number(stats['lagrange_where_violated'])} / {number(stats['lagrange_where_satisfied'])}, "
                f"imitation weight {stats['imitation_weight']:.3f}, violated label shared by "
                f"{stats['neighbour_agreement']:.0%} of the nearest states "
                f"(chance {stats['neighbour_agreement_by_chance']:.0%}); states : λ by slack / tolerance "
                + ", ".join(
                    f"[{row['from']:g}, {row['to']:g}) {row['states']} : {number(row['lagrange'])}"
                    for row in stats["lagrange_by_relative_slack"]
                )
            )
        everywhere = results[run.name]["all"]
        print(
            "  λ quantiles 10/50/90/99 %: "
            + " / ".join(f"{everywhere['lagrange_quantiles'][q]:.3f}" for q in ("0.1", "0.5", "0.9", "0.99"))
            + f", λ > 1 in {everywhere['share_lagrange_above_1']:.0%} of states, rank correlation of λ with the "
            f"tolerance {everywhere['lagrange_tolerance_rank_correlation']:+.2f} and with the slack "
            f"{everywhere['lagrange_slack_rank_correlation']:+.2f}"
        )
        criteria = lambda_criteria(results[run.name])
        ratio = criteria["violated_over_satisfied"]
        print(
            f"  issue 15's criteria: (a) λ violated / satisfied {'undefined' if ratio is None else f'{ratio:.2f}×'} "
            f"{'passes' if criteria['a_passes'] else 'fails'}; (b) highest λ in {criteria['highest_lambda_phase']}, "
            f"tightest bound in {criteria['tightest_bound_phase']}: {'passes' if criteria['b_passes'] else 'fails'}"
        )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
