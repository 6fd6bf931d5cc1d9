"""One method against its baselines, cell by cell (task × human): steps to 90 %, censored-median ratios, rank tests.

Reads the run JSONs of ``run_grid.py`` from one or more result folders (a verdict's runs and its baselines' may live in
different folders), and for every task and copilot profile where the method has runs prints and writes: each method's
steps to 90 % per seed, its censored median and how many seeds reached 90 %; the method's median over each
baseline's (exact, or a bound where a median seed did not reach 90 % within the budget); the exact two-sided
Mann–Whitney test on the seeds (:func:`sb3_silri.analysis.metrics.censored_rank_test`); the median copilot-free
trials; and the updates every run received, so that a comparison on unequal compute shows.

    python benchmarks/compare_methods.py benchmarks/results/issue15_verdict benchmarks/results/grid_v2 \\
        benchmarks/results/gym_hil --method silri_spread_dual_ascent_proportional \\
        --against hil_serl silri_released silri silri_spread_dual_ascent --output benchmarks/results/issue15_fifth.json
"""

import argparse
import json
import pathlib

import numpy as np

from sb3_silri.analysis.metrics import censored_median, censored_rank_test
from sb3_silri.analysis.tables import compute_cell, group, load, median_ratio, time_to_target


def seeds_cell(runs: list[dict]) -> dict:
    """:return: Per seed (in seed order) steps to 90 %, final success and trials; the censored median; seeds reached"""
    runs = sorted(runs, key=lambda run: run["seed"])
    steps = [time_to_target(run)[0] for run in runs]
    trials = [run.get("robustness") or {} for run in runs]

    def median_of(key: str) -> float | None:
        values = [trial[key] for trial in trials if trial.get(key) is not None]
        return float(np.median(values)) if values else None

    median = censored_median(steps)
    return {
        "seeds": [run["seed"] for run in runs],
        "steps_to_90": steps,
        "censored_median": float(median) if np.isfinite(median) else None,
        "reached": sum(value is not None for value in steps),
        "budget": max(run["budget"] for run in runs),
        "trials_without_disturbance_median": median_of("without_disturbance"),
        "trials_with_disturbance_median": median_of("with_disturbance"),
        "compute": compute_cell(runs),
    }


def compare(groups: dict, method: str, baselines: list[str]) -> dict[str, dict]:
    """:return: Per "task, profile" cell where ``method`` has runs: its seeds and, per baseline with runs there, the
    baseline's seeds, the median ratio and the rank test"""
    cells = {}
    for task, name, profile in sorted(key for key in groups if key[1] == method):
        mine = seeds_cell(groups[(task, name, profile)])
        cell = {"method": mine, "against": {}}
        for baseline in baselines:
            runs = groups.get((task, baseline, profile))
            if not runs:
                continue
            theirs = seeds_cell(runs)
            relation, ratio = median_ratio(mine["steps_to_90"], theirs["steps_to_90"], max(mine["budget"], theirs["budget"]))
            faster, p_value = censored_rank_test(mine["steps_to_90"], theirs["steps_to_90"])
            cell["against"][baseline] = {
                **theirs,
                "ratio_relation": relation,
                "ratio": ratio,
                "faster_pairs": faster,
                "pairs": len(mine["seeds"]) * len(theirs["seeds"]),
                "rank_test_p": p_value,
            }
        cells[f"{task}, {profile}"] = cell
    return cells


def steps_text(cell: dict) -> str:
    per_seed = " / ".join("–" if value is None else f"{value:,.0f}" for value in cell["steps_to_90"])
    median = "beyond the budget" if cell["censored_median"] is None else f"{cell['censored_median']:,.0f}"
    return f"{per_seed}; median {median} ({cell['reached']}/{len(cell['seeds'])})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=pathlib.Path, help="result folders of run_grid.py (their *.json)")
    parser.add_argument("--method", required=True, help="the method compared (a grid method name, as in its JSONs)")
    parser.add_argument("--against", nargs="+", required=True, help="the baselines' method names")
    parser.add_argument("--output", type=pathlib.Path, required=True, help="JSON to write")
    args = parser.parse_args()
    results = [result for folder in args.folders for result in load(folder)]
    groups = group(results)
    if not any(key[1] == args.method for key in groups):
        known = ", ".join(sorted({key[1] for key in groups})) or "none"
        raise SystemExit(f"no runs of {args.method!r} in {', '.join(map(str, args.folders))} (methods there: {known})")
    cells = compare(groups, args.method, args.against)
    for name, cell in cells.items():
        print(f"{name}: {args.method} {steps_text(cell['method'])}; updates {cell['method']['compute']}")
        for baseline, row in cell["against"].items():
            ratio = "undefined" if row["ratio"] is None else f"{row['ratio_relation']} {row['ratio']:.2f}".lstrip("= ")
            print(
                f"  / {baseline}: {ratio} (theirs {steps_text(row)}); faster in {row['faster_pairs']:g} of {row['pairs']} "
                f"seed pairs, exact two-sided p = {row['rank_test_p']:.3f}; updates {row['compute']}"
            )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(cells, indent=1))


if __name__ == "__main__":
    main()
