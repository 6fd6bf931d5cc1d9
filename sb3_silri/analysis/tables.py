"""The result tables (markdown) and figures of a grid (:mod:`sb3_silri.analysis.grid`): the paper's RQ1–RQ4, the headline
ratio and the change from an earlier grid (``benchmarks/summarize_grid.py`` is its command line). Figures are medians
over seeds with the min–max band; steps to 90 % as in :mod:`sb3_silri.analysis.metrics`.
"""

import json
import pathlib
import warnings
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sb3_silri.analysis import metrics
from sb3_silri.analysis.grid import Run
from sb3_silri.analysis.metrics import TARGET, WINDOW, censored_median, censored_rank_test, sliding_mean
from sb3_silri.silri.presets import HEADLINE_PRESETS, PAPER_ABLATIONS


def time_to_target(result: dict) -> tuple[float | None, float | None]:
    """:return: A run result's env steps and wall-clock seconds to 90 % (:func:`metrics.time_to_target`), or None"""
    return metrics.time_to_target(result["episodes"])


def final(result: dict, key: str) -> float:
    """:return: The mean of ``key`` over a run result's last ``WINDOW`` episodes"""
    return metrics.final(result["episodes"], key)


#: SiLRI and the paper's ablations of it (RQ3), as the grid names them: the ablation presets and the "w/o RL" class.
ABLATIONS = ("silri", *(f"silri_{name}" for name in PAPER_ABLATIONS), "silri_no_rl")
#: Every SiLRI setting whose steps to 90 % the headline divides by HIL-SERL's.
SILRI_VARIANTS = ("silri", *(f"silri_{name}" for name in HEADLINE_PRESETS))


def spread(values: list[float], digits: int = 2) -> str:
    if not values:
        return "–"
    return f"{np.median(values):.{digits}f} [{min(values):.{digits}f}, {max(values):.{digits}f}]"


def reached_cell(values: list[float | None], digits: int = 0) -> str:
    hits = [value for value in values if value is not None]
    if not hits:
        return f"not reached (0/{len(values)})"
    note = "" if len(hits) == len(values) else f", reached {len(hits)}/{len(values)}"
    return f"{spread(hits, digits)}{note}"


def load(folder: pathlib.Path) -> list[dict]:
    """:return: The run results in ``folder``: the JSON files named as grid runs (other JSON beside them is skipped)"""
    results = []
    for path in sorted(folder.glob("*.json")):
        try:
            Run.parse(path.stem)
        except ValueError:
            continue
        results.append(json.loads(path.read_text()))
    return results


def group(results: list[dict]) -> dict[tuple[str, str, str], list[dict]]:
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for result in results:
        groups[(result["task"], result["method"], result["profile"])].append(result)
    return groups


def compute_cell(runs: list[dict]) -> str:
    """The compute the runs received: critic / actor updates per env step, pre-training updates, learner seconds."""
    counts = [run["updates"] for run in runs if run.get("updates")]
    if not counts:
        return "not recorded"
    steps = [run["episodes"][-1]["env_steps"] for run in runs if run.get("updates")]
    critic = np.median([c["critic_updates"] / n for c, n in zip(counts, steps, strict=True)])
    actor = np.median([c["actor_updates"] / n for c, n in zip(counts, steps, strict=True)])
    seconds = [c["learner_seconds"] for c in counts if c.get("learner_seconds") is not None]
    learner = f"{np.median(seconds):.0f} s" if seconds else "–"
    return f"{critic:.2f} / {actor:.2f} (+{np.median([c['pretrain_updates'] for c in counts]):.0f}) / {learner}"


def table_head(title: str, header: str, note: str | None = None) -> list[str]:
    """
    :param title: The ``###`` title
    :param header: The column names, separated by ``" | "``
    :param note: A line between title and table, if any
    :return: The table's Markdown lines before its rows
    """
    columns = header.count(" | ") + 1
    return [f"### {title}", "", *([note, ""] if note else []), f"| {header} |", "|" + "---|" * columns]


def rq1_table(groups: dict, profile: str = "unskilled") -> list[str]:
    lines = table_head(
        f"RQ1: time to 90 % autonomous success ({profile} human; pure RL has none)",
        "task | method | seeds | env steps to 90 % | wall-clock to 90 % (s) | final success | final intervention ratio "
        "| final episode length | compute",
        "Compute: critic / actor updates per env step (+ pre-training updates) / learner seconds, medians over seeds.",
    )
    for (task, method, run_profile), runs in sorted(groups.items()):
        if run_profile not in (profile, "none"):
            continue
        times = [time_to_target(run) for run in runs]
        lines.append(
            f"| {task} | {method} | {len(runs)} | {reached_cell([t[0] for t in times])} | "
            f"{reached_cell([t[1] for t in times])} | {spread([final(r, 'autonomous_success') for r in runs])} | "
            f"{spread([final(r, 'intervention_ratio') for r in runs])} | "
            f"{spread([final(r, 'episode_length') for r in runs], 1)} | {compute_cell(runs)} |"
        )
    return lines


def median_ratio(first: list[float | None], second: list[float | None], budget: float) -> tuple[str, float | None]:
    """
    One method's censored median steps to 90 % over another's. A median seed that did not reach 90 % took longer
    than the budget, so the ratio is exact where both medians reached it and a bound where one did not.

    :param first: Steps to 90 % per seed (None: not reached)
    :param second: The same for the method divided by
    :param budget: The runs' env-step budget
    :return: ``("=", ratio)``; ``("<", bound)`` where only ``second``'s median lies beyond the budget; ``(">", bound)``
        where only ``first``'s does; ``("undefined", None)`` where both do
    """
    first_median, second_median = censored_median(first), censored_median(second)
    if np.isfinite(first_median) and np.isfinite(second_median):
        return "=", float(first_median / second_median)
    if np.isfinite(second_median):
        return ">", float(budget / second_median)
    if np.isfinite(first_median):
        return "<", float(first_median / budget)
    return "undefined", None


def headline(groups: dict, profile: str = "unskilled") -> list[str]:
    """SiLRI's median steps to 90 % over HIL-SERL's, per task. A seed that did not reach 90 % counts as
    slower than the budget, so a median over more than half reached seeds is exact and otherwise a bound."""
    lines = ["### Headline: SiLRI's median env steps to 90 % divided by HIL-SERL's", ""]
    for task, variant in sorted({(key[0], method) for key in groups for method in SILRI_VARIANTS}):
        silri_runs = groups.get((task, variant, profile), [])
        hil_serl_runs = groups.get((task, "hil_serl", profile), [])
        if not silri_runs or not hil_serl_runs:
            continue
        silri = [time_to_target(r)[0] for r in silri_runs]
        hil_serl = [time_to_target(r)[0] for r in hil_serl_runs]
        budget = max(r["budget"] for r in silri_runs + hil_serl_runs)
        seeds = (
            f"env steps to 90 %, median [min, max] over the seeds that reached it: SiLRI {reached_cell(silri)}; "
            f"HIL-SERL {reached_cell(hil_serl)}"
        )
        relation, value = median_ratio(silri, hil_serl, budget)
        if relation == "=":
            ratio = f"**{value:.2f}**;"
        elif relation == ">":
            ratio = f"**> {value:.2f}**, SiLRI's median seed did not reach 90 % in {budget:,.0f} steps;"
        elif relation == "<":
            ratio = f"**< {value:.2f}**, HIL-SERL's median seed did not reach 90 % in {budget:,.0f} steps;"
        else:
            ratio = "not defined, neither median seed reached 90 %;"
        label = task if variant == "silri" else f"{task}, {variant}"
        faster, p_value = censored_rank_test(silri, hil_serl)
        test = (
            f"; SiLRI faster in {faster:g} of {len(silri) * len(hil_serl)} seed pairs, exact two-sided p = {p_value:.2f}"
            " (Mann–Whitney, not reached as slowest)"
        )
        lines.append(f"- {label}: {ratio} {seeds}{test}")
    return [*lines, ""]


def changes_table(groups: dict, old_groups: dict, profile: str = "unskilled") -> list[str]:
    """
    An earlier grid (old) against this one (new), per task and method (a new SiLRI variant against the old
    ``silri``): censored-median steps to 90 %, their ratio new / old (:func:`median_ratio`) with the exact rank test
    (:func:`metrics.censored_rank_test`), final success and copilot-free trials.
    """
    lines = table_head(
        "What changed: the earlier grid (old) against this one (new)",
        "task | method (new) | old method | seeds old / new | steps to 90 % old → new | new / old (rank test) "
        "| final success old → new | trials without disturbance old → new",
        "Steps to 90 %: censored median over seeds (a seed that did not reach 90 % counts as slower than the budget); "
        "the rank test counts the seed pairs where new is faster, with its exact two-sided p.",
    )

    def ratio_cell(runs: list[dict], old_runs: list[dict]) -> str:
        new_steps = [time_to_target(run)[0] for run in runs]
        old_steps = [time_to_target(run)[0] for run in old_runs]
        relation, value = median_ratio(new_steps, old_steps, max(run["budget"] for run in runs + old_runs))
        bound = "" if relation == "=" else f"{relation} "  # "> " or "< " where a median seed did not reach 90 %
        ratio = "undefined" if value is None else f"{bound}{value:.2f}"
        faster, p_value = censored_rank_test(new_steps, old_steps)
        return f"{ratio} (faster in {faster:g} of {len(new_steps) * len(old_steps)} pairs, p = {p_value:.2f})"

    def median_steps(runs: list[dict]) -> str:
        value = censored_median([time_to_target(run)[0] for run in runs])
        return f"{value:,.0f}" if np.isfinite(value) else f"> {max(run['budget'] for run in runs):,}"

    def median_of(runs: list[dict], value) -> str:
        return f"{np.median([value(run) for run in runs]):.2f}"

    for (task, method, run_profile), runs in sorted(groups.items()):
        if run_profile != profile:
            continue
        old_method = "silri" if method in SILRI_VARIANTS else method
        old_runs = old_groups.get((task, old_method, profile))
        if not old_runs:
            continue
        lines.append(
            f"| {task} | {method} | {old_method} | {len(old_runs)} / {len(runs)} | "
            f"{median_steps(old_runs)} → {median_steps(runs)} | {ratio_cell(runs, old_runs)} | "
            f"{median_of(old_runs, lambda r: final(r, 'autonomous_success'))} → "
            f"{median_of(runs, lambda r: final(r, 'autonomous_success'))} | "
            f"{median_of(old_runs, lambda r: r['robustness']['without_disturbance'])} → "
            f"{median_of(runs, lambda r: r['robustness']['without_disturbance'])} |"
        )
    return lines


def human_effort_table(groups: dict, profile: str = "unskilled", baseline: str = "hil_serl") -> list[str]:
    """
    The operator's time at the controls: env steps the human drove until 90 % (:func:`metrics.human_steps_to_target`),
    per task and method, beside the env steps to 90 %; each method's censored median over ``baseline``'s with the
    exact rank test. A seed that never reached 90 % counts as more effort than any that did.
    """
    lines = table_head(
        f"Operator effort: env steps the human drove until 90 % ({profile} human)",
        "task | method | seeds | human steps to 90 % | env steps to 90 % | human steps in the whole run "
        f"| human steps / {baseline}'s | rank test (pairs with less effort, p)",
        f"Censored medians over seeds (not reached: more than any reached); ratio and rank test against {baseline}.",
    )
    for (task, method, run_profile), runs in sorted(groups.items()):
        if run_profile != profile:
            continue
        effort = [metrics.human_steps_to_target(run["episodes"]) for run in runs]
        steps = [time_to_target(run)[0] for run in runs]
        whole = [float(sum(row["intervention_steps"] for row in run["episodes"])) for run in runs]
        reference = groups.get((task, baseline, profile))
        ratio, test = "–", "–"
        if reference and method != baseline:
            reference_effort = [metrics.human_steps_to_target(run["episodes"]) for run in reference]
            first, second = censored_median(effort), censored_median(reference_effort)
            if np.isfinite(first) and np.isfinite(second) and second > 0:
                ratio = f"{first / second:.2f}"
            elif np.isfinite(second):
                ratio = "> (median seed not reached)"
            elif np.isfinite(first):
                ratio = f"< ({baseline}'s median seed not reached)"
            else:
                ratio = "undefined"
            less, p_value = censored_rank_test(effort, reference_effort)
            test = f"{less:g} of {len(effort) * len(reference_effort)}, p = {p_value:.2f}"
        lines.append(
            f"| {task} | {method} | {len(runs)} | {reached_cell(effort)} | {reached_cell(steps)} | {spread(whole, 0)} "
            f"| {ratio} | {test} |"
        )
    return lines


def table_row(*cells: object) -> str:
    """:return: A Markdown table row of ``cells``"""
    return f"| {' | '.join(str(cell) for cell in cells)} |"


def rq2_table(groups: dict) -> list[str]:
    def robustness(runs: list[dict], key: str) -> str:
        # None: trials with the disturbance on a task with no object to move.
        return spread([run["robustness"][key] for run in runs if run["robustness"][key] is not None])

    head = table_head(
        "RQ2: robustness (copilot-free trials per trained policy; the object is moved once per episode)",
        "task | method | profile | success without disturbance | success with disturbance",
    )
    return head + [
        table_row(*key, robustness(runs, "without_disturbance"), robustness(runs, "with_disturbance"))
        for key, runs in sorted(groups.items())
    ]


def rq4_table(groups: dict) -> list[str]:
    head = table_head(
        "RQ4: skilled vs unskilled human",
        "task | method | profile | env steps to 90 % | final success | final intervention ratio",
    )
    return head + [
        table_row(
            *key,
            reached_cell([time_to_target(run)[0] for run in runs]),
            spread([final(run, "autonomous_success") for run in runs]),
            spread([final(run, "intervention_ratio") for run in runs]),
        )
        for key, runs in sorted(groups.items())
        if key[1] in ("silri", "hg_dagger") and key[2] != "none"
    ]


def curve(runs: list[dict], key: str, grid: np.ndarray) -> np.ndarray:
    """Each run's smoothed ``key`` against env steps, interpolated onto ``grid``: (runs, len(grid))."""
    curves = []
    for run in runs:
        steps = np.array([row["env_steps"] for row in run["episodes"]])
        values = sliding_mean(np.array([row[key] for row in run["episodes"]], dtype=float))
        curves.append(np.interp(grid, steps, values, left=np.nan))
    return np.array(curves)


def cumulative_curve(runs: list[dict], key: str, grid: np.ndarray) -> np.ndarray:
    """Each run's running total of ``key`` against env steps, interpolated onto ``grid``: (runs, len(grid))."""
    curves = []
    for run in runs:
        steps = np.array([row["env_steps"] for row in run["episodes"]])
        totals = np.cumsum([row[key] for row in run["episodes"]], dtype=float)
        curves.append(np.interp(grid, steps, totals, left=np.nan, right=np.nan))
    return np.array(curves)


def figure(groups: dict, task: str, selection: list[tuple[str, str]], path: pathlib.Path, title: str) -> None:
    keys = (("autonomous_success", "autonomous success"), ("intervention_ratio", "intervention ratio"))
    fig, axes = plt.subplots(1, len(keys) + 1, figsize=(16, 4))
    budget = max(run["budget"] for runs in groups.values() for run in runs)
    grid = np.linspace(0, budget, 200)
    for method, profile in selection:
        runs = groups.get((task, method, profile))
        if not runs:
            continue
        for axis, (key, label) in zip(axes[:-1], keys, strict=True):
            values = curve(runs, key, grid)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # before a run's first episode: NaN columns
                median, low, high = (np.nanmedian(values, 0), np.nanmin(values, 0), np.nanmax(values, 0))
            axis.plot(grid, median, label=f"{method} ({profile}, {len(runs)} seeds)")
            axis.fill_between(grid, low, high, alpha=0.15)
            axis.set_xlabel("env steps")
            axis.set_ylabel(f"{label} ({WINDOW}-episode mean)")
            axis.set_ylim(-0.02, 1.02)
            axis.grid(alpha=0.3)
        # The operator's time at the controls so far, in env steps the human drove.
        values = cumulative_curve(runs, "intervention_steps", grid)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            axes[-1].plot(grid, np.nanmedian(values, 0), label=f"{method} ({profile})")
            axes[-1].fill_between(grid, np.nanmin(values, 0), np.nanmax(values, 0), alpha=0.15)
    axes[-1].set_xlabel("env steps")
    axes[-1].set_ylabel("human-driven steps so far")
    axes[-1].grid(alpha=0.3)
    axes[0].axhline(TARGET, color="grey", linestyle=":", linewidth=1)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
