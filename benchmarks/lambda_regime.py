"""λ against the paper's appendix: the batch-mean λ, the constraint distance, Σσβ and the slack of every SiLRI run.

The paper reports the batch-mean λ rising above 1 early in training (π far from β) and settling near 0.3. This
reads each SiLRI run's own learner scalars (TensorBoard ``train/lambda_mean``, ``train/bc_distance``,
``train/behavior_std_mean``, ``train/constraint_slack``, logged every few episodes from the first learner step)
and says, per run, whether λ is in that regime and, where the slack stays negative, which term keeps it there:
the slack is ``distance − Σσβ − c`` (Σσβ = κ·σ̄β), so it is negative because Σσβ alone exceeds the distance, or
because c does the rest.

    python benchmarks/lambda_regime.py benchmarks/results/grid_v2/runs/silri_*__FetchReach__* \
        --output benchmarks/results/lambda_regime.json
"""

import argparse
import glob
import json
import pathlib
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sb3_silri.analysis.grid import Run
from sb3_silri.analysis.metrics import read_learner_scalars

SCALARS = {
    "lambda": "train/lambda_mean",
    "distance": "train/bc_distance",
    "std_mean": "train/behavior_std_mean",
    "slack": "train/constraint_slack",
}
#: The paper's appendix: batch-mean λ above 1 early, settling near 0.3.
PAPER_EARLY_LAMBDA, PAPER_SETTLED_LAMBDA = 1.0, 0.3


def constraint_settings(run_folder: pathlib.Path) -> tuple[float, float, str]:
    """:return: κ, c and the distance kind of the run's saved model"""
    from sb3_silri.analysis.constraint import load_run_model
    from sb3_silri.analysis.grid import Run

    path = next(p for p in glob.glob(str(run_folder / "logs" / "**" / "*.zip"), recursive=True) if "best" not in p)
    model = load_run_model(pathlib.Path(path), Run.parse(run_folder.name).task)
    return model.constraint.kappa, float(model.constraint.relaxation), model.constraint.kind


def regime(scalars: dict[str, np.ndarray], kappa: float, relaxation: float) -> dict:
    """Where this run's λ stands against the paper's, and which term sets the sign of its slack."""
    n = len(scalars["step"])
    early, late = slice(0, max(1, n // 10)), slice(n - max(1, n // 4), n)
    std_sum = kappa * scalars["std_mean"]

    def phase(part: slice) -> dict[str, float]:
        distance, spread, slack = (float(np.mean(values[part])) for values in (scalars["distance"], std_sum, scalars["slack"]))
        if slack >= 0:
            binding = "violated on average: the distance exceeds Σσβ + c"
        elif spread > distance:
            binding = "negative because Σσβ alone exceeds the distance"
        else:
            binding = "negative only through c: the distance exceeds Σσβ"
        return {
            "lambda": float(np.mean(scalars["lambda"][part])),
            "distance": distance,
            "std_sum": spread,
            "relaxation": relaxation,
            "slack": slack,
            "binding": binding,
        }

    return {
        "lambda_first": float(scalars["lambda"][0]),
        "lambda_max": float(scalars["lambda"].max()),
        "lambda_final": float(scalars["lambda"][-1]),
        "rose_above_1": bool(scalars["lambda"].max() > PAPER_EARLY_LAMBDA),
        "rose_above_start": bool(scalars["lambda"].max() > scalars["lambda"][0] + 1e-3),
        "fraction_of_logs_with_positive_slack": float(np.mean(scalars["slack"] > 0)),
        "early": phase(early),
        "late": phase(late),
        "paper_regime": bool(scalars["lambda"].max() > PAPER_EARLY_LAMBDA and 0.1 <= scalars["lambda"][-1] <= 0.6),
    }


def plot(task: str, runs: dict[str, dict], path: pathlib.Path) -> None:
    panels = (("lambda", "batch-mean λ"), ("distance", "distance π–μβ"), ("std_sum", "Σσβ (κ·σ̄β)"), ("slack", "slack"))
    fig, axes = plt.subplots(1, len(panels), figsize=(16, 3.6))
    colours: dict[str, str] = {}
    for name, run in sorted(runs.items()):
        method = Run.parse(name).method
        colour = colours.setdefault(method, f"C{len(colours)}")
        for axis, (key, label) in zip(axes, panels, strict=True):
            axis.plot(
                run["series"]["step"],
                run["series"][key],
                color=colour,
                alpha=0.7,
                linewidth=1,
                label=method if key == "lambda" and name.endswith("seed0") else None,
            )
            axis.set_title(label, fontsize=9)
            axis.set_xlabel("env steps")
            axis.grid(alpha=0.3)
    axes[0].axhline(PAPER_EARLY_LAMBDA, color="grey", linestyle=":", linewidth=1)
    axes[0].axhline(PAPER_SETTLED_LAMBDA, color="grey", linestyle="--", linewidth=1)
    axes[3].axhline(0.0, color="grey", linewidth=1)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{task}: λ, distance, Σσβ and slack per run (dotted: paper's early λ > 1; dashed: settled 0.3)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="run folders of run_grid.py (SiLRI variants)")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("benchmarks/results/lambda_regime.json"))
    args = parser.parse_args()
    results: dict[str, dict] = {}
    by_task: dict[str, dict[str, dict]] = defaultdict(dict)
    for folder in args.runs:
        kappa, relaxation, distance_kind = constraint_settings(folder)
        scalars = read_learner_scalars(folder, SCALARS)
        scalars["std_sum"] = kappa * scalars["std_mean"]
        summary = regime(scalars, kappa, relaxation)
        summary.update(kappa=kappa, distance_kind=distance_kind, n_logs=len(scalars["step"]))
        results[folder.name] = summary
        task = Run.parse(folder.name).task
        by_task[task][folder.name] = {"series": {key: values.tolist() for key, values in scalars.items()}}
        print(
            f"{folder.name}: λ {summary['lambda_first']:.2f} → max {summary['lambda_max']:.2f} "
            f"→ {summary['lambda_final']:.2f}; "
            f"late distance {summary['late']['distance']:.3f}, Σσβ {summary['late']['std_sum']:.3f}, c {relaxation}, "
            f"slack {summary['late']['slack']:+.3f} ({summary['late']['binding']})",
            flush=True,
        )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=1))
    for task, runs in by_task.items():
        plot(task, runs, args.output.with_name(f"{args.output.stem}_{task}.png"))


if __name__ == "__main__":
    main()
