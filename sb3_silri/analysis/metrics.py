"""Readers and statistics of human-in-the-loop runs, shared by the plots, the benchmark scripts and the tests.

The per-episode metrics of a run are the rows of its ``hil_metrics.csv`` (written by
:class:`sb3_silri.common.callbacks.HILMetricsCallback`). Success is autonomous success (no human step in the
episode), smoothed over each episode and its ``WINDOW - 1`` predecessors; "steps to 90 %" is the env-step count of
the first episode whose smoothed success over a full window reaches ``TARGET``.
"""

import csv
import glob
import itertools
import math
import pathlib
from collections import defaultdict

import numpy as np

CSV_NAME = "hil_metrics.csv"
#: Episodes per sliding window of the success rate.
WINDOW = 10
#: The autonomous success the benchmark times ("steps to 90 %").
TARGET = 0.9


def read_metrics(path: pathlib.Path) -> list[dict[str, float]]:
    """
    :param path: A ``hil_metrics.csv`` file
    :return: One row per episode, every field as a float
    """
    with open(path, newline="") as file:
        return [{key: float(value) for key, value in row.items()} for row in csv.DictReader(file)]


def read_run(path: pathlib.Path) -> dict[str, np.ndarray]:
    """
    :param path: A ``hil_metrics.csv`` file
    :return: Column name → values
    """
    rows = read_metrics(path)
    if not rows:
        raise ValueError(f"{path} holds no episode yet")
    return {key: np.array([row[key] for row in rows]) for key in rows[0]}


def read_learner_scalars(run_folder: pathlib.Path, tags: dict[str, str]) -> dict[str, np.ndarray]:
    """
    The learner's TensorBoard scalars of one grid run (``run_folder/tb/**/events.*``; a resumed run's latest event
    folder).

    :param run_folder: A run folder of ``benchmarks/run_grid.py``
    :param tags: Name → TensorBoard tag (``{"q": "train/q_mean"}``)
    :return: ``step`` (env steps) and each named scalar on the steps all of them were logged at
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    event_folders = sorted(
        {pathlib.Path(path).parent for path in glob.glob(str(run_folder / "tb" / "**" / "events.*"), recursive=True)}
    )
    if not event_folders:
        raise FileNotFoundError(f"no TensorBoard event file under {run_folder / 'tb'}")
    accumulator = EventAccumulator(str(event_folders[-1]), size_guidance={"scalars": 0})
    accumulator.Reload()
    missing = sorted(set(tags.values()) - set(accumulator.Tags()["scalars"]))
    if missing:
        raise KeyError(f"{event_folders[-1]} has no scalar {', '.join(missing)} (was it a run of this learner?)")
    series = {name: {event.step: event.value for event in accumulator.Scalars(tag)} for name, tag in tags.items()}
    steps = sorted(set.intersection(*(set(values) for values in series.values())))
    return {"step": np.array(steps), **{name: np.array([series[name][s] for s in steps]) for name in tags}}


def sliding_mean(values: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """
    :param values: Per-episode values
    :param window: Episodes per window: each one and its ``window - 1`` predecessors
    :return: The smoothed values
    """
    cumulative = np.cumsum(np.insert(values, 0, 0.0))
    index = np.arange(1, len(values) + 1)
    start = np.maximum(0, index - window)
    return (cumulative[index] - cumulative[start]) / (index - start)


def find_runs(folders: list[pathlib.Path]) -> list[pathlib.Path]:
    """
    :param folders: Run folders, or folders above them
    :return: Every ``hil_metrics.csv`` below them, except those a resumed run superseded (see :func:`superseded`)
    """
    found = []
    for folder in folders:
        found += [folder] if folder.is_file() else sorted(folder.rglob(CSV_NAME))
    if not found:
        raise FileNotFoundError(
            f"no {CSV_NAME} under {', '.join(map(str, folders))}: train with the HIL metrics callback first"
        )
    dropped = superseded(found)
    return [path for path in found if path not in dropped]


def superseded(paths: list[pathlib.Path]) -> set[pathlib.Path]:
    """
    A run resumed from a checkpoint (``--resume`` into the same TensorBoard folder) writes a new CSV that starts with
    the checkpointed episodes of the run it continues, row for row, wall-clock included, which no independent run
    does. Of each such lineage only the CSV that reaches the most env steps is a run; the others are its past.

    :param paths: ``hil_metrics.csv`` files
    :return: Those superseded by a resumed run
    """
    first_rows: dict[pathlib.Path, tuple[dict[str, str], float]] = {}
    for path in paths:
        with open(path) as file:
            rows = list(csv.DictReader(file))
        if rows:
            first_rows[path] = (rows[0], float(rows[-1]["env_steps"]))
    lineages: dict[tuple, list[pathlib.Path]] = defaultdict(list)
    for path, (first, _) in first_rows.items():
        lineages[(path.parent.parent, tuple(sorted(first.items())))].append(path)
    dropped = set()
    for members in lineages.values():
        furthest = max(members, key=lambda path: first_rows[path][1])
        dropped.update(path for path in members if path != furthest)
    return dropped


def time_to_target(episodes: list[dict[str, float]]) -> tuple[float | None, float | None]:
    """
    :param episodes: A run's per-episode rows (:func:`read_metrics`)
    :return: env steps and wall-clock seconds at which the smoothed autonomous success first reaches ``TARGET`` over a
        full window, or None
    """
    success = sliding_mean(np.array([row["autonomous_success"] for row in episodes], dtype=float))
    # Only full windows count: one lucky first episode is not 90 %.
    reached = np.flatnonzero(success >= TARGET)
    reached = reached[reached >= WINDOW - 1]
    if len(reached) == 0:
        return None, None
    row = episodes[int(reached[0])]
    return row["env_steps"], row["wall_clock_s"]


def human_steps_to_target(episodes: list[dict[str, float]]) -> float | None:
    """
    :param episodes: A run's per-episode rows (:func:`read_metrics`)
    :return: The env steps the human drove (``intervention_steps``) from the first episode up to and including the
        one where the smoothed autonomous success first reaches ``TARGET`` over a full window (the operator's time at
        the controls, in control periods), or None if it never does
    """
    success = sliding_mean(np.array([row["autonomous_success"] for row in episodes], dtype=float))
    reached = np.flatnonzero(success >= TARGET)
    reached = reached[reached >= WINDOW - 1]
    if len(reached) == 0:
        return None
    return float(sum(row["intervention_steps"] for row in episodes[: int(reached[0]) + 1]))


def final(episodes: list[dict[str, float]], key: str) -> float:
    """:return: The mean of ``key`` over the last ``WINDOW`` episodes"""
    return float(np.mean([row[key] for row in episodes[-WINDOW:]]))


def censored_median(values: list[float | None]) -> float:
    """Median of steps-to-90 % with "not reached" as +inf: a run that did not reach 90 % within its budget took
    longer than any that did. Finite only where more than half of the seeds reached 90 %."""
    return float(np.median([np.inf if value is None else value for value in values]))


#: The most seed splits :func:`censored_rank_test` enumerates (C(20, 10) = 184,756: ten seeds against ten).
MAX_RANK_TEST_SPLITS = 200_000


def censored_rank_test(first: list[float | None], second: list[float | None]) -> tuple[float, float]:
    """
    Whether one method's steps to 90 % are shorter than another's beyond seed noise: the Mann–Whitney U with "not
    reached" (None) as slower than every reached value and ties counted as halves, and its exact two-sided p under
    the permutation null (every split of the pooled seeds into the two groups equally likely; no normal
    approximation, which five seeds a side cannot carry).

    :param first: Steps to 90 % per seed of one method (None: not reached)
    :param second: The same for the other method
    :return: U (the pairs where ``first`` is faster, of len(first)·len(second)) and the share of splits whose U lies
        at least as far from its mean as the observed one
    """
    if not first or not second:
        raise ValueError(f"censored_rank_test needs seeds on both sides, got {len(first)} and {len(second)}")
    splits = math.comb(len(first) + len(second), len(first))
    if splits > MAX_RANK_TEST_SPLITS:
        raise ValueError(
            f"censored_rank_test enumerates every split: {len(first)} against {len(second)} seeds is {splits:,} splits, "
            f"more than {MAX_RANK_TEST_SPLITS:,}; compare fewer seeds"
        )
    pooled = np.array([np.inf if value is None else value for value in [*first, *second]], dtype=float)
    # Midranks: each value's rank among the pooled seeds, ties (every "not reached" among them) sharing their mean.
    ranks = np.array([np.sum(pooled < value) + (np.sum(pooled == value) + 1) / 2 for value in pooled])
    n, m = len(first), len(second)

    def first_faster(chosen: list[int]) -> float:
        # A group's rank sum minus n(n + 1)/2 counts its slower pairs (ties as halves); the rest of n·m are faster.
        return n * m - (float(ranks[chosen].sum()) - n * (n + 1) / 2)

    observed = first_faster(list(range(n)))
    distance = abs(observed - n * m / 2)
    at_least_as_far = sum(
        abs(first_faster(list(chosen)) - n * m / 2) >= distance - 1e-9 for chosen in itertools.combinations(range(n + m), n)
    )
    return float(observed), at_least_as_far / splits
