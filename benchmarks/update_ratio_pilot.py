"""Issue 38's design pilot: runs at several learner steps per env step, their success and their learner's health.

    python benchmarks/update_ratio_pilot.py RUN_FOLDER [RUN_FOLDER ...] --output benchmarks/results/issue38_pilot/summary.json

Each run folder holds one ``sb3-silri-zoo train`` run (``-params gradient_steps:N``), named
``<algo>__<task>__<profile>__utd<N>__seed<s>``, with the metrics callback's ``hil_metrics.csv`` and
``learner_health.jsonl`` somewhere below it. Per run: sliding 10-episode autonomous success at given env steps, env
steps to the first 10-episode window at ≥ 50 % and ≥ 90 %, the final success (the last 20 episodes) and whether the run
collapsed, and the health statistics (the mean of the measurements in each env-step bin); then the design sweep's
declared rule, 8 learner steps per env step against 2, per method and seed.
"""

import argparse
import csv
import json
import pathlib

import numpy as np

FINAL_EPISODES = 20
HEALTH_KEYS = (
    "q_online_mean",
    "q_minus_return",
    "monte_carlo_return",
    "td_error",
    "target_q_spread",
    "q_intervention_mean",
    "critic_dormant_fraction",
    "critic_dead_fraction",
    "critic_feature_rank",
    "critic_parameter_norm",
    "actor_parameter_norm",
    "critic_grad_norm",
    "actor_grad_norm",
    "lambda_mean",
    "behavior_log_std_mean",
)


def read_run(folder: pathlib.Path) -> tuple[list[dict], list[dict]]:
    metrics = next(folder.rglob("hil_metrics.csv"))
    with open(metrics) as file:
        episodes = [{key: float(value) for key, value in row.items()} for row in csv.DictReader(file)]
    with open(next(folder.rglob("learner_health.jsonl"))) as file:
        health = [json.loads(line) for line in file]
    return episodes, health


def summarize(folder: pathlib.Path, at_steps: list[int], bins: list[int], window: int = 10) -> dict:
    episodes, health = read_run(folder)
    success = np.array([row["autonomous_success"] for row in episodes])
    steps = np.array([row["env_steps"] for row in episodes])
    sliding = np.array([success[max(0, i - window + 1) : i + 1].mean() for i in range(len(success))])
    full = np.arange(len(success)) >= window - 1

    def first(threshold: float) -> float | None:
        reached = np.flatnonzero(full & (sliding >= threshold))
        return float(steps[reached[0]]) if len(reached) else None

    def success_at(step: int) -> float | None:
        before = np.flatnonzero(steps <= step)
        # A run that ended within an episode of the budget counts as having reached it.
        return float(sliding[before[-1]]) if len(before) and steps[-1] >= 0.99 * step else None

    health_steps = np.array([row["env_steps"] for row in health])
    binned = {}
    for low, high in zip([0, *bins[:-1]], bins, strict=True):
        rows = [row for row, step in zip(health, health_steps, strict=True) if low < step <= high]
        if rows:
            present = [key for key in HEALTH_KEYS if any(key in row for row in rows)]
            binned[f"{low}-{high}"] = {key: float(np.mean([row[key] for row in rows if key in row])) for key in present}
    utd = int(folder.name.split("__utd")[1].split("__")[0])
    return {
        "run": folder.name,
        "learner_steps_per_env_step": utd,
        "env_steps": int(steps[-1]) if len(steps) else 0,
        "episodes": len(episodes),
        "learner_updates": int(episodes[-1]["learner_updates"]) if episodes else 0,
        "success_at": {str(step): success_at(step) for step in at_steps},
        "env_steps_to_50": first(0.5),
        "env_steps_to_90": first(0.9),
        "best_window": float(sliding[full].max()) if full.any() else None,
        # The declared rule's "final success": autonomous success over the last 20 episodes; a collapse is a run whose
        # 10-episode window reached 90 % and whose final success is below 50 %.
        "final_success": float(success[-FINAL_EPISODES:].mean()) if len(success) else None,
        "collapse": bool(first(0.9) is not None and success[-FINAL_EPISODES:].mean() < 0.5),
        "health_by_env_steps": binned,
    }


def censored(env_steps: float | None) -> float:
    """:return: The env steps to a success rate, infinite for a run that never reached it"""
    return float("inf") if env_steps is None else env_steps


def rule(summaries: list[dict], high: int = 8, low: int = 2, tolerance: float = 0.1) -> dict[str, dict]:
    """
    The design sweep's declared rule, per method and seed, with 50 % for the censored 90 %: ``high`` learner steps
    per env step are no worse than ``low`` if they reach 50 % no later (or neither does) and end with a final success
    at least ``low``'s minus ``tolerance``. A remedy's run at ``high`` is held to the plain run at ``low``, and to the
    same remedy's run at ``low`` where there is one.
    """

    def key(summary: dict) -> tuple[str, str, str, int]:
        # <method>__<task>__<profile>__utd<N>[__<remedy>]__seed<s>
        parts = summary["run"].split("__")
        remedy = "+".join(part for part in parts[4:] if not part.startswith("seed"))
        return parts[0], remedy, parts[-1].removeprefix("seed"), summary["learner_steps_per_env_step"]

    by_key = {key(summary): summary for summary in summaries}
    verdicts = {}
    for (method, remedy, seed, utd), fast in sorted(by_key.items()):
        if utd != high:
            continue
        # A remedy's run at ``high`` is held to the plain run at ``low`` and, where it ran, to the same remedy at ``low``
        # (which tells the remedy's share of a gain from the compute's).
        name = f"{method}{f' with {remedy}' if remedy else ''} seed {seed}"
        for against in dict.fromkeys(("", remedy)):
            slow = by_key.get((method, against, seed, low))
            if slow is None:
                continue
            sooner = censored(fast["env_steps_to_50"]) <= censored(slow["env_steps_to_50"])
            holds = fast["final_success"] >= slow["final_success"] - tolerance
            verdicts[name + (f" against {against} at {low}" if against else "")] = {
                f"to_50_at_{high}": fast["env_steps_to_50"],
                f"to_50_at_{low}": slow["env_steps_to_50"],
                f"final_at_{high}": fast["final_success"],
                f"final_at_{low}": slow["final_success"],
                "collapse": fast["collapse"] or slow["collapse"],
                "no_worse": bool(sooner and holds and not fast["collapse"]),
            }
    return verdicts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path)
    parser.add_argument("--at", nargs="+", type=int, default=[2_000, 4_000, 6_000, 8_000, 10_000, 12_000])
    parser.add_argument("--bins", nargs="+", type=int, default=[1_000, 2_000, 3_000, 4_000, 6_000, 8_000, 12_000])
    parser.add_argument("--output", type=pathlib.Path, required=True)
    args = parser.parse_args()
    summaries = [summarize(run, args.at, args.bins) for run in args.runs]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps({"runs": summaries, "rule_8_against_2": rule(summaries)}, indent=2) + "\n")
    for summary in summaries:
        print(json.dumps({key: value for key, value in summary.items() if key != "health_by_env_steps"}))
    for name, verdict in rule(summaries).items():
        print(name, json.dumps(verdict))


if __name__ == "__main__":
    main()
