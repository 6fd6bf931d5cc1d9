"""Is a high λ(s) on clearly satisfied states holding π inside its bound, or not needed there? (issue 15)

Measured on fixed states that the run's simulated human visits (:mod:`sb3_silri.analysis.lagrange_probe`):

    # the critic's counterfactual on trained runs, no training
    python benchmarks/lagrange_probe.py snapshot benchmarks/results/issue15/runs/silri_spread_dual_ascent__FetchPush__* \\
        --output benchmarks/results/lagrange_probe_snapshot.json
    # grid runs with the probe callback, then their time traces summarised
    python benchmarks/lagrange_probe.py train --method silri_spread_dual_ascent --task FetchPush --seeds 0 1 2 \\
        --output benchmarks/results/issue15_probe
    python benchmarks/lagrange_probe.py summarize benchmarks/results/issue15_probe \\
        --output benchmarks/results/lagrange_probe_FetchPush.json
"""

import argparse
import inspect
import json
import pathlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch as th

from sb3_silri.analysis.grid import Run, execute
from sb3_silri.analysis.lagrange_probe import (
    ASCENT_STEP_LENGTH,
    ASCENT_STEPS,
    CLEARLY_SATISFIED,
    HELD_HIGH,
    PROBE_FIELDS,
    held_high_summary,
    human_states,
    longest_held_high,
    probe,
    save_states,
    tracking_agreement,
)


def snapshot(args: argparse.Namespace) -> None:
    from sb3_silri.analysis.constraint import load_run_model, run_folder_parts
    from sb3_silri.common.safe_pickle import load_vecnormalize

    results = {}
    for run in args.runs:
        model_path, statistics_path, task, profile = run_folder_parts(run)
        model = load_run_model(model_path, task)
        normalizer = load_vecnormalize(statistics_path)
        raw_obs, phases = human_states(task, profile, args.episodes, args.seed)
        values = probe(model, normalizer.normalize_obs(raw_obs), ASCENT_STEPS, ASCENT_STEP_LENGTH)
        results[run.name] = held_high_summary(values, phases)
        print(run.name)
        print_summary(results[run.name])
    write(args.output, results)


def print_summary(summary: dict[str, dict]) -> None:
    for phase, row in summary.items():
        share = row["held_high_critic_leaves_bound"]
        low = row["low_critic_leaves_bound"]
        print(
            f"  {phase:>9}: {row['states']:4d} states, {row['clearly_satisfied_held_high']:4d} clearly satisfied with "
            f"λ ≥ {HELD_HIGH}: critic ascent leaves the bound in {'-' if share is None else f'{share:.0%}'}"
            f" (median r_Q {fmt(row['held_high_critic_relative_slack_median'])}, outward pull "
            f"{fmt(row['held_high_outward_pull_median'])} against imitation pull "
            f"{fmt(row['held_high_imitation_pull_median'])}); {row['clearly_satisfied_low']} with lower λ: "
            f"{'-' if low is None else f'{low:.0%}'}"
        )


def fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:+.3f}"


def train(args: argparse.Namespace) -> None:
    output = args.output.resolve()
    runs = [Run(args.method, args.task, args.profile, seed, args.budget) for seed in args.seeds]
    states_path = output / f"probe_states_{args.task}_{args.profile}.npz"
    if not states_path.exists():
        save_states(states_path, *human_states(args.task, args.profile, args.episodes, args.seed))

    def one(run: Run) -> str:
        callback = {
            "sb3_silri.analysis.lagrange_probe.LagrangeProbe": {
                "states": str(states_path),
                "output": str(output / "runs" / run.name / "lagrange_probe.npz"),
                "every": args.every,
                "ascent_steps": ASCENT_STEPS,
                "ascent_step_length": ASCENT_STEP_LENGTH,
            }
        }
        return execute(run, output, args.trials, [], [callback])

    output.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.workers) as pool:
        for message in pool.map(one, runs):
            print(message, flush=True)


def multiplier_range(trace: dict[str, np.ndarray]) -> tuple[float, float]:
    """:return: The floor and ceiling of λ in the run that wrote ``trace``; traces written before the probe stored them
    (issue 15's, at 78e586d) come from configs that leave both at SiLRI's defaults."""
    if "lagrange_floor" in trace:
        return float(trace["lagrange_floor"]), float(trace["lagrange_ceiling"])
    from sb3_silri.silri.constraints import DualAscentLagrangeUpdate

    defaults = inspect.signature(DualAscentLagrangeUpdate).parameters
    return defaults["floor"].default, defaults["ceiling"].default


def summarize(args: argparse.Namespace) -> None:
    results = {}
    # A train --output holds runs/<run>/lagrange_probe.npz; the committed results keep only the traces, traces/<run>.npz.
    traces = {path.parent.name: path for path in args.folder.glob("runs/*/lagrange_probe.npz")}
    traces.update({path.stem: path for path in args.folder.glob("traces/*.npz")})
    if not traces:
        raise SystemExit(f"{args.folder}: no runs/*/lagrange_probe.npz or traces/*.npz (was it a train --output?)")
    for name, path in sorted(traces.items()):
        with np.load(path) as file:
            trace = {name: file[name] for name in file.files}
        phases = trace["phases"]
        lagrange, relative_slack = trace["lagrange"], trace["relative_slack"]
        floor, ceiling = multiplier_range(trace)
        last = {name: trace[name][-1] for name in trace if name in PROBE_FIELDS}
        held_at_end = (last["relative_slack"] < CLEARLY_SATISFIED) & (last["lagrange"] >= HELD_HIGH)
        longest = longest_held_high(lagrange, relative_slack)
        per_phase = {}
        for phase in [*dict.fromkeys(phases.tolist()), "all"]:
            here = np.ones(len(phases), dtype=bool) if phase == "all" else phases == phase
            per_phase[str(phase)] = {
                "tracking_agreement": tracking_agreement(lagrange[:, here], relative_slack[:, here], floor, ceiling),
                # Added after the declared run (not one of its readings): requests that hold at both ends.
                "tracking_agreement_persistent_requests": tracking_agreement(
                    lagrange[:, here], relative_slack[:, here], floor, ceiling, persistent=True
                ),
                "tracking_agreement_satisfied_requests": tracking_agreement(
                    lagrange[:, here], np.minimum(relative_slack[:, here], 0.0), floor, ceiling
                ),
                "tracking_agreement_violated_requests": tracking_agreement(
                    lagrange[:, here], np.maximum(relative_slack[:, here], 0.0), floor, ceiling
                ),
                "held_high_at_end": int((here & held_at_end).sum()),
                "held_high_at_end_longest_probes_median": (
                    float(np.median(longest[here & held_at_end])) if (here & held_at_end).any() else None
                ),
                # λ and r over time, medians over the phase's states, one per probe
                "lagrange_median": np.median(lagrange[:, here], axis=1).tolist(),
                "relative_slack_median": np.median(relative_slack[:, here], axis=1).tolist(),
                "violated_share": (relative_slack[:, here] > 0).mean(axis=1).tolist(),
                "critic_leaves_bound_share": (trace["critic_relative_slack"][:, here] > 0).mean(axis=1).tolist(),
            }
        results[name] = {
            "env_steps": trace["env_steps"].tolist(),
            "probe_interval": int(np.diff(trace["env_steps"]).min()) if len(trace["env_steps"]) > 1 else None,
            "at_end": held_high_summary(last, phases),
            "over_time": per_phase,
        }
        print(f"{name}: {len(trace['env_steps'])} probes to {trace['env_steps'][-1]} env steps")
        print_summary(results[name]["at_end"])
        for phase, row in per_phase.items():
            print(
                f"  {phase:>9}: λ follows its own slack in {fmt_share(row['tracking_agreement'])} of clear requests "
                f"({fmt_share(row['tracking_agreement_persistent_requests'])} of those still clear at the next probe) "
                f"(down {fmt_share(row['tracking_agreement_satisfied_requests'])}, up "
                f"{fmt_share(row['tracking_agreement_violated_requests'])}); {row['held_high_at_end']} states held high "
                f"at the end, for a median {row['held_high_at_end_longest_probes_median']} consecutive probes"
            )
    write(args.output, results)


def fmt_share(value: float | None) -> str:
    return "-" if value is None else f"{value:.0%}"


def write(path: pathlib.Path | None, results: dict) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("snapshot", "train"):
        sub = commands.add_parser(name)
        sub.add_argument("--episodes", type=int, default=10, help="episodes of the human whose states are probed")
        sub.add_argument("--seed", type=int, default=90_000, help="seed of the human and of the first reset")
        sub.add_argument("--output", type=pathlib.Path, default=None)
    commands.choices["snapshot"].add_argument("runs", nargs="+", type=pathlib.Path, help="grid run folders of SiLRI")
    training = commands.choices["train"]
    training.add_argument("--method", default="silri_spread_dual_ascent")
    training.add_argument("--task", default="FetchPush")
    training.add_argument("--profile", default="unskilled")
    training.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    training.add_argument("--budget", type=int, default=20_000)
    training.add_argument("--every", type=int, default=250, help="env steps between probes")
    training.add_argument("--trials", type=int, default=15, help="robustness trials per trained policy")
    training.add_argument("--workers", type=int, default=3)
    summary = commands.add_parser("summarize")
    summary.add_argument("folder", type=pathlib.Path, help="the --output of train")
    summary.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.command == "train" and args.output is None:
        parser.error("train needs --output")
    {"snapshot": snapshot, "train": train, "summarize": summarize}[args.command](args)


if __name__ == "__main__":
    main()
