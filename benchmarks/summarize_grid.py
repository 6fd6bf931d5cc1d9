"""Summarise a grid of ``run_grid.py``: the paper's RQ1–RQ4 as a markdown table file and PNG figures
(:mod:`sb3_silri.analysis.tables`).

    python benchmarks/summarize_grid.py benchmarks/results/grid

Success is autonomous success (no human step in the episode), smoothed over each episode and its 9
predecessors (spec §4); "steps to 90 %" is the env-step count of the first episode whose smoothed success
over a full window reaches 0.9, "not reached" when none does; "human steps to 90 %" the env steps the human drove up
to that episode (the operator's time at the controls). Figures are medians over seeds with the min–max band.
"""

import argparse
import pathlib

from sb3_silri.analysis.tables import (
    ABLATIONS,
    changes_table,
    figure,
    group,
    headline,
    human_effort_table,
    load,
    rq1_table,
    rq2_table,
    rq4_table,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=pathlib.Path)
    parser.add_argument("--output", type=pathlib.Path, default=None, help="where summary.md and the PNGs go")
    parser.add_argument("--compare", type=pathlib.Path, default=None, help="an earlier grid's folder: adds old → new")
    args = parser.parse_args()
    output = args.output or args.folder
    output.mkdir(parents=True, exist_ok=True)
    results = load(args.folder)
    if not results:
        raise SystemExit(f"no run results (*.json) in {args.folder}: run benchmarks/run_grid.py first")
    groups = group(results)
    lines = [*headline(groups), *rq1_table(groups), "", *human_effort_table(groups), ""]
    if any(profile == "skilled" for (_, _, profile) in groups):
        lines += [*human_effort_table(groups, "skilled"), ""]
    lines += [*rq2_table(groups), "", *rq4_table(groups), ""]
    if args.compare is not None:
        lines += [*changes_table(groups, group(load(args.compare))), ""]
    figures = []
    for task in sorted({key[0] for key in groups}):
        methods = sorted({(m, p) for (t, m, p) in groups if t == task and p in ("unskilled", "none")})
        for name, selection, title in (
            ("rq1", [mp for mp in methods if mp[0] not in ABLATIONS[1:]], f"RQ1 {task}: methods"),
            ("rq3", [(m, "unskilled") for m in ABLATIONS], f"RQ3 {task}: SiLRI ablations"),
            ("rq4", [(m, p) for m in ("silri", "hg_dagger") for p in ("skilled", "unskilled")], f"RQ4 {task}: human skill"),
        ):
            path = output / f"{name}_{task}.png"
            figure(groups, task, selection, path, title)
            figures.append(path)
    lines += [f"![{path.stem}]({path.name})" for path in figures]
    text = "\n".join(lines) + "\n"
    (output / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
