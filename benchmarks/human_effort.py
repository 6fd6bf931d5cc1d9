"""The operator's time at the controls until 90 %, from committed step-based grids (no new runs): per task, method and
human, the env steps the human drove up to the first full 10-episode window at 90 % autonomous success, censored
medians over seeds and the exact rank test against HIL-SERL (:func:`sb3_silri.analysis.tables.human_effort_table`).

    python benchmarks/human_effort.py benchmarks/results/grid_v2 benchmarks/results/gym_hil \\
        benchmarks/results/issue15_panda_seeds34 benchmarks/results/issue15_verdict --output benchmarks/results/human_effort.md
"""

import argparse
import pathlib

from sb3_silri.analysis.tables import group, human_effort_table, load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=pathlib.Path, help="grid result folders (their run JSON files)")
    parser.add_argument("--output", type=pathlib.Path, default=None, help="markdown file")
    args = parser.parse_args()
    results = [result for folder in args.folders for result in load(folder)]
    if not results:
        raise SystemExit(f"no run results (*.json) in {', '.join(map(str, args.folders))}")
    groups = group(results)
    lines = [f"Runs from {', '.join(str(folder) for folder in args.folders)}.", ""]
    for profile in ("unskilled", "skilled"):
        if any(run_profile == profile for (_, _, run_profile) in groups):
            lines += [*human_effort_table(groups, profile), ""]
    text = "\n".join(lines)
    print(text)
    if args.output is not None:
        args.output.write_text(text)


if __name__ == "__main__":
    main()
