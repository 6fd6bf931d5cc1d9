"""Where SiLRI's constraint binds: β's σ, λ(s) and the slack of Eq. (3) per task phase, for trained runs
(``benchmarks/constraint_by_phase.py`` is its command line).

For each SiLRI run of the grid (its zoo log folder holds the model and VecNormalize's statistics), the
run's own simulated human (its copilot profile) drives ``--episodes`` episodes of the run's task; at every state it visits the
script records the phase of the human's task (the scripted expert's phase), and, from the trained model,
β's mean standard deviation σ̄β(s), λ(s), the constraint distance d(π(s), μβ(s)) of the run's own setting (squared,
norm, standardized or spread) and the slack d − tolerance (κσ̄β + c, χ²_k(q) for the standardized constraint, β's
q-spread for the spread one). A state
with positive slack is one where the constraint is violated and Eq. (11) raises λ(s).

    python benchmarks/constraint_by_phase.py benchmarks/results/grid/runs/silri__FetchPush__unskilled__seed* \\
        --output benchmarks/results/constraint_by_phase.json
"""

import collections
import dataclasses
import itertools
import pathlib
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import silri_envs  # noqa: F401
from sb3_silri import SiLRI
from sb3_silri.analysis.grid import Run
from sb3_silri.common.safe_load import load_weights_only
from sb3_silri.common.safe_pickle import load_vecnormalize
from silri_envs.copilots.simulated import SimulatedCopilot


def run_folder_parts(run: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path, str, str]:
    """:return: The model file, the VecNormalize statistics, the task and the copilot profile of a grid run folder"""
    models = sorted(run.glob("logs/*/*/*.zip"))
    if not models:
        raise SystemExit(f"{run}: no trained model under logs/ (was the run finished?)")
    model = models[-1]
    parsed = Run.parse(run.name)
    return model, model.with_suffix("") / "vecnormalize.pkl", parsed.task, parsed.profile


def load_run_model(model_path: pathlib.Path, task: str) -> SiLRI:
    """:return: A grid run's trained SiLRI, read without unpickling (:func:`~sb3_silri.common.safe_load.load_weights_only`)"""
    import gymnasium as gym

    return load_weights_only(SiLRI, model_path, gym.make(f"silri/{task}-v0", copilot_profile=None))


@dataclasses.dataclass
class VisitedStates:
    """The states a run's human visited, as the trained SiLRI model sees them."""

    model: SiLRI
    observations: dict[str, np.ndarray]  # normalised as the model was trained, stacked over states
    phases: np.ndarray  # the human's task phase in each state
    behavior_std_mean: np.ndarray  # σ̄β(s)
    lagrange: np.ndarray  # λ(s)
    distance: np.ndarray  # the run's constraint distance between π(s) and μβ(s)
    slack: np.ndarray  # distance − the run's tolerance
    # mean_i σβ_i(s)⁻² over the dims where β still spreads (σ > 1e-3): what the standardized distance weights each dim
    # by. A dim the human never varies (Fetch's gripper on FetchPush) sits at β's floor, 1e-5, and would swamp it.
    behavior_precision_mean: np.ndarray
    tolerance: np.ndarray  # what the distance may reach there: κσ̄β + c, χ²_k(q) or β's q-spread
    actor_lagrange: np.ndarray  # the multiplier the actor's loss uses: λ(s), or max(0, λ + K_p·r) (SiLRI.actor_lagrange)


def human_rollout(task: str, profile: str, episodes: int, seed: int) -> Iterator[tuple[dict[str, np.ndarray], str]]:
    """
    :param task: A silri_envs task name (``FetchPush``)
    :param profile: The copilot profile whose simulated human drives every step
    :param episodes: Episodes driven (episode i resets with ``seed + i``)
    :param seed: Seed of the human and of the first reset
    :return: Each visited state's raw observation and the human's task phase there, in order
    """
    copilot = SimulatedCopilot(task, profile, "always", seed=seed)
    env = gym.make(f"silri/{task}-v0", copilot=copilot)
    idle = np.zeros(env.action_space.shape, dtype=np.float32)
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            done = False
            while not done:
                yield obs, copilot.human.phase(obs)
                obs, _, terminated, truncated, _ = env.step(idle)
                done = terminated or truncated
    finally:
        env.close()


@th.no_grad()
def visit_states(run: pathlib.Path, episodes: int, seed: int) -> VisitedStates:
    """
    :param run: A grid run folder of SiLRI
    :param episodes: Episodes the run's simulated human drives
    :param seed: Seed of the human and of the first reset
    :return: Every state visited, with the trained model's β, λ and constraint there
    """
    model_path, statistics_path, task, profile = run_folder_parts(run)
    model = load_run_model(model_path, task)
    normalizer = load_vecnormalize(statistics_path)
    policy = model.policy
    observations, phases, rows = collections.defaultdict(list), [], []
    for obs, phase in human_rollout(task, profile, episodes, seed):
        normalized = normalizer.normalize_obs(obs)
        tensor, _ = policy.obs_to_tensor(normalized)
        mean, std = policy.behavior(tensor)
        actions = policy.actor(tensor)[:, : policy.n_continuous_actions]
        distance = model.constraint.distance(actions, mean, std)
        std_mean = std.mean(dim=1, keepdim=True)
        tolerance = model.constraint.tolerance(std)
        slack = model.constraint.slack(distance, std, tolerance)
        spread = std[std > 1e-3]
        precision = float((spread**-2).mean()) if spread.numel() else float("nan")
        lagrange = policy.lagrange(tensor)
        actor_lagrange = model.actor_lagrange(tensor, lagrange, mean, std)
        rows.append(
            (
                float(std_mean),
                float(lagrange),
                float(distance),
                float(slack),
                precision,
                float(tolerance),
                float(actor_lagrange),
            )
        )
        phases.append(phase)
        for key, value in normalized.items():
            observations[key].append(np.asarray(value, dtype=np.float32))
    table = np.array(rows)
    return VisitedStates(
        model,
        {key: np.stack(values) for key, values in observations.items()},
        np.array(phases),
        *table.T,
    )


def rank_correlation(first: np.ndarray, second: np.ndarray) -> float:
    """:return: Spearman's rank correlation of two samples (ranks by sorting; ties are rare among float λ and bounds)"""
    if np.ptp(first) == 0 or np.ptp(second) == 0:
        return float("nan")  # a constant (the standardized constraint's χ² bound) has no order
    ranks = [np.argsort(np.argsort(values)).astype(float) for values in (first, second)]
    return float(np.corrcoef(*ranks)[0, 1])


#: Edges of the relative slack (slack / tolerance) by which :func:`constraint_by_phase` splits the states: clearly
#: inactive (the distance is under half its tolerance), near the boundary on either side, and clearly violated.
RELATIVE_SLACK_EDGES = (-0.5, 0.0, 0.5)


def lagrange_by_relative_slack(lagrange: np.ndarray, relative_slack: np.ndarray) -> list[dict[str, float | int | None]]:
    """
    λ(s) against how far each state is from its constraint's boundary, in units of its tolerance. Complementary
    slackness asks λ(s) = 0 where the constraint is inactive (relative slack well below 0) and λ(s) > 0 where it is
    active or violated; issue 15's criterion (a) splits at 0 only, so it counts the states held on the boundary by a
    positive λ, half of them a hair inside it, as "satisfied".

    :param lagrange: λ(s) per state
    :param relative_slack: (distance − tolerance) / tolerance per state
    :return: One entry per bin of :data:`RELATIVE_SLACK_EDGES`: its edges, the states in it and their mean λ (None if
        there are none)
    """
    edges = (-np.inf, *RELATIVE_SLACK_EDGES, np.inf)
    rows = []
    for low, high in itertools.pairwise(edges):
        inside = (relative_slack >= low) & (relative_slack < high)
        rows.append(
            {
                "from": float(low),
                "to": float(high),
                "states": int(inside.sum()),
                "lagrange": float(lagrange[inside].mean()) if inside.any() else None,
            }
        )
    return rows


def separation(lagrange: np.ndarray, violated: np.ndarray, satisfied: np.ndarray) -> float | None:
    """:return: Mean λ over the violated states / mean λ over the satisfied ones; None where either set is empty or
    the satisfied states' mean λ is 0 (the actor's multiplier max(0, λ + K_p·r) can be 0 on all of them)"""
    if not violated.any() or not satisfied.any() or not lagrange[satisfied].mean() > 0:
        return None
    return float(lagrange[violated].mean() / lagrange[satisfied].mean())


def chance_agreement(violated_share: float) -> float:
    """:return: The share of neighbours with a state's label if labels were drawn independently: p² + (1 − p)²"""
    return violated_share**2 + (1.0 - violated_share) ** 2


def neighbour_label_agreement(features: np.ndarray, labels: np.ndarray, neighbours: int) -> np.ndarray:
    """
    How mixed violated and satisfied states lie in state space: for each state, the share of its nearest other states
    (Euclidean, on the features as the λ network sees them) that carry the same label. A λ(s) that is a smooth function
    of the state can be high on the violated states and low on the satisfied ones only where this share is high; where
    it is near chance (p² + (1 − p)² for a share p of violated states) the two kinds are interleaved, and a network
    regressed onto per-state targets returns their local mean.

    :param features: One row per state
    :param labels: One boolean per state (violated or not)
    :param neighbours: How many nearest other states each state is compared with
    :return: Per state, the share of its neighbours with its label
    """
    if not 0 < neighbours < len(features):
        raise ValueError(f"neighbours={neighbours} must lie between 1 and the number of states less one ({len(features) - 1})")
    squared = (features**2).sum(axis=1)
    distances = squared[:, None] + squared[None, :] - 2.0 * features @ features.T
    np.fill_diagonal(distances, np.inf)  # a state is not its own neighbour
    nearest = np.argsort(distances, axis=1, kind="stable")[:, :neighbours]
    return (labels[nearest] == labels[:, None]).mean(axis=1)


def constraint_by_phase(
    run: pathlib.Path, episodes: int, seed: int, neighbours: int = 5, multiplier: str = "network"
) -> dict[str, dict[str, float]]:
    """
    :param run: A grid run folder of SiLRI
    :param episodes: Episodes the human drives
    :param seed: Seed of the human and of the first reset
    :param neighbours: States each state is compared with for :func:`neighbour_label_agreement`
    :param multiplier: Which λ the statistics read: "network", λ(s) itself, or "actor", the multiplier the actor's
        loss uses (the same unless the run has ``lagrange_proportional_gain``)
    :return: Per phase: states, mean σ̄β, λ, the constraint distance, slack, the fraction of states with positive
        slack, the mean λ over those states and over the others and their ratio, the largest λ, and how often a
        state's nearest neighbours share its violated label (with the share chance gives); over all states also λ's quantiles,
        the share of states with λ > 1, and the rank correlations of λ with the tolerance (negative: λ is high where
        the human's bound is tight) and with the slack
    """
    if multiplier not in ("network", "actor"):
        raise ValueError(f"multiplier must be 'network' or 'actor', got {multiplier!r}")
    visited = visit_states(run, episodes, seed)
    if multiplier == "actor":
        visited = dataclasses.replace(visited, lagrange=visited.actor_lagrange)
    all_violated = visited.slack > 0
    features = np.concatenate([values.reshape(len(values), -1) for values in visited.observations.values()], axis=1)
    agreement = neighbour_label_agreement(features.astype(np.float64), all_violated, neighbours)
    summary = {}
    standardized = visited.model.constraint.kind == "standardized"
    # "all" is every visited state: issue 15's criterion compares λ over violated and satisfied states there.
    for phase in [*dict.fromkeys(visited.phases), "all"]:
        here = np.ones_like(visited.slack, dtype=bool) if phase == "all" else visited.phases == phase
        violated = here & (visited.slack > 0)
        summary[str(phase)] = {
            "states": int(here.sum()),
            "behavior_std_mean": float(visited.behavior_std_mean[here].mean()),
            "lagrange": float(visited.lagrange[here].mean()),
            "bc_distance": float(visited.distance[here].mean()),
            "constraint_slack": float(visited.slack[here].mean()),
            "tolerance": float(visited.tolerance[here].mean()),
            "violated_fraction": float(violated.sum() / here.sum()),
            "lagrange_where_violated": float(visited.lagrange[violated].mean()) if violated.any() else None,
            "lagrange_where_satisfied": float(visited.lagrange[here & ~violated].mean()) if (here & ~violated).any() else None,
            "lagrange_max": float(visited.lagrange[here].max()),
            # Issue 15's criterion (a) within the phase: λ over violated states / λ over satisfied ones.
            "lagrange_separation": separation(visited.lagrange, violated, here & ~violated),
            "neighbour_agreement": float(agreement[here].mean()),
            "neighbour_agreement_by_chance": chance_agreement(float(violated.sum() / here.sum())),
            "lagrange_by_relative_slack": lagrange_by_relative_slack(
                visited.lagrange[here], visited.slack[here] / visited.tolerance[here]
            ),
            # The actor's pull towards μβ per unit of displacement, median over the phase's states (a few states where
            # β is very sure make the mean heavy-tailed): λ for the squared distance, λ·σβ⁻² per dim for the
            # standardized one (its gradient is 2λ(π − μβ)/σβ²). Where this is high, π is held to the human.
            "imitation_weight": float(
                np.median(visited.lagrange[here] * (visited.behavior_precision_mean[here] if standardized else 1.0))
            ),
        }
    lagrange = visited.lagrange
    summary["all"].update(
        {
            "lagrange_quantiles": {str(q): float(np.quantile(lagrange, q)) for q in (0.1, 0.25, 0.5, 0.75, 0.9, 0.99)},
            "share_lagrange_above_1": float((lagrange > 1).mean()),
            "lagrange_tolerance_rank_correlation": rank_correlation(lagrange, visited.tolerance),
            "lagrange_slack_rank_correlation": rank_correlation(lagrange, visited.slack),
        }
    )
    return summary


def lambda_criteria(summary: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """
    Issue 15's two criteria on one run's :func:`constraint_by_phase` summary, as its design gates declare them in
    ``docs/results.md``: (a) mean λ over violated states ≥ 3 × mean λ over satisfied states, over all visited states;
    (b) the phase with the highest mean λ is the phase with the smallest mean bound (the human's most consistent).

    :param summary: Per phase (and ``"all"``) statistics of one run
    :return: The ratio of (a) (None where there is no violated state, or the satisfied states' mean λ is 0) and
        whether (a) passes, the phase of the highest λ, the phase of the tightest bound and whether they agree
    """
    everywhere = summary["all"]
    phases = [name for name in summary if name != "all"]
    violated, satisfied = everywhere["lagrange_where_violated"], everywhere["lagrange_where_satisfied"]
    measured = violated is not None and satisfied is not None
    # With a mean λ of exactly 0 on the satisfied states the ratio is undefined, but (a) holds if any violated state
    # has λ > 0: the criterion is the inequality, not the ratio.
    ratio = violated / satisfied if measured and satisfied > 0 else None
    highest = max(phases, key=lambda name: summary[name]["lagrange"])
    tightest = min(phases, key=lambda name: summary[name]["tolerance"])
    return {
        "violated_over_satisfied": ratio,
        "a_passes": measured and violated > 0 and violated >= 3.0 * satisfied,
        "highest_lambda_phase": highest,
        "tightest_bound_phase": tightest,
        "b_passes": highest == tightest,
    }
