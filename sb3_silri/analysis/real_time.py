"""The paper's own measure: online training in real time on the actor–learner split, the actor paced by the clock and
the learner free-running. Minutes (and the operator's minutes) to 90 % from the per-episode rows of
:mod:`sb3_silri.distributed.real_time`, and the comparison of two methods (``benchmarks/real_time.py`` is the command
line)."""

from collections.abc import Iterable
from typing import Any

import numpy as np

from sb3_silri.analysis.metrics import TARGET, WINDOW, censored_median, censored_rank_test, sliding_mean


def merge_rows(clock_rows: list[dict[str, float]], counters: list[dict[str, float]]) -> list[dict[str, float]]:
    """
    :param clock_rows: The actor's per-episode rows (:class:`EpisodeClock`)
    :param counters: The learner's counters at each episode it stored, in the same order (the actor's one
        chunk stream arrives in order), the current ones last
    :return: Each episode's row with the learner's counters at the time it stored the episode
    """
    return [{**row, **counter} for row, counter in zip(clock_rows, counters, strict=False)]


def time_to_target(
    rows: list[dict[str, float]], control_period: float, window: int = WINDOW, target: float = TARGET
) -> dict[str, float | None]:
    """
    :param rows: A run's merged per-episode rows
    :param control_period: Seconds per env step (the operator drives one step per period)
    :param window: Episodes of the sliding mean (paper: 10)
    :param target: Autonomous success to reach
    :return: Minutes, operator minutes (steps the human drove, times the period) and env steps at the first full
        window whose mean autonomous success reaches ``target`` (None where it was never reached), and the critic
        updates per env step reached by then
    """
    success = sliding_mean(np.array([row["autonomous_success"] for row in rows], dtype=float), window)
    reached = [index for index in np.flatnonzero(success >= target) if index >= window - 1]
    if not reached:
        return {"minutes": None, "human_minutes": None, "env_steps": None, "critic_updates_per_env_step": None}
    index = int(reached[0])
    row = rows[index]
    human_steps = sum(r["intervention_steps"] for r in rows[: index + 1])
    critic = row.get("n_critic_updates")
    return {
        "minutes": row["wall_clock_s"] / 60.0,
        "human_minutes": human_steps * control_period / 60.0,
        "env_steps": row["env_steps"],
        "critic_updates_per_env_step": None if critic is None else critic / max(row["env_steps"], 1),
    }


def summarize_run(rows: list[dict[str, float]], control_period: float, window: int = WINDOW) -> dict[str, Any]:
    """:return: Time to 90 % (:func:`time_to_target`), the final window's success, totals and the reached UTD"""
    last = rows[-1] if rows else {}
    env_steps = last.get("env_steps", 0)
    return {
        "to_target": time_to_target(rows, control_period, window),
        "final_autonomous_success": float(np.mean([r["autonomous_success"] for r in rows[-window:]])) if rows else 0.0,
        "episodes": len(rows),
        "env_steps": env_steps,
        "minutes": last.get("wall_clock_s", 0.0) / 60.0,
        "human_minutes": sum(r["intervention_steps"] for r in rows) * control_period / 60.0,
        "critic_updates_per_env_step": last.get("n_critic_updates", 0) / max(env_steps, 1),
        "learner_steps_per_env_step": last.get("n_updates", 0) / max(env_steps, 1),
    }


#: Final success below which a run that reached the target counts as collapsed (issue 38's declared verdict)
COLLAPSE_BELOW = 0.5


def collapsed(summary: dict[str, Any], below: float = COLLAPSE_BELOW) -> bool:
    """
    :param summary: A run's :func:`summarize_run`
    :param below: Final success under which a run that reached the target has lost it
    :return: Whether the run reached the target and then ended with its final window's success below ``below``
    """
    return summary["to_target"]["minutes"] is not None and summary["final_autonomous_success"] < below


def compare(first: Iterable[dict[str, Any]], second: Iterable[dict[str, Any]], key: str) -> dict[str, Any]:
    """
    :param first: One method's run summaries (:func:`summarize_run`), refused runs left out
    :param second: Another's
    :param key: ``minutes`` or ``human_minutes`` (to 90 %)
    :return: Both censored medians, their ratio where both are finite, and the exact rank test (pairs in which the
        first was faster, two-sided p)
    """
    a = [run["to_target"][key] for run in first]
    b = [run["to_target"][key] for run in second]
    median_a, median_b = censored_median(a), censored_median(b)
    faster, p_value = censored_rank_test(a, b)
    ratio = median_a / median_b if np.isfinite(median_a) and np.isfinite(median_b) and median_b > 0 else None
    return {
        "first": median_a,
        "second": median_b,
        "ratio": ratio,
        "first_faster_pairs": faster,
        "pairs": len(a) * len(b),
        "p": p_value,
    }
