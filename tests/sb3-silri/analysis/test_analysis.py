"""Small pieces of sb3_silri.analysis that the benchmark scripts' numbers rest on."""

import math

import numpy as np
import pytest

from sb3_silri.analysis.constraint import rank_correlation


def test_rank_correlation_is_spearmans():
    values = np.array([0.3, 0.1, 5.0, 2.0, 0.7])
    assert rank_correlation(values, values**3) == pytest.approx(1.0)
    assert rank_correlation(values, -np.log(values)) == pytest.approx(-1.0)
    # Ranks (2, 1, 5, 4, 3) against (1, 2, 3, 4, 5): d = (1, −1, 2, 0, −2), 1 − 6·Σd²/(n(n² − 1)) = 1 − 60/120.
    assert rank_correlation(values, np.arange(5.0)) == pytest.approx(0.5)
    assert math.isnan(rank_correlation(values, np.ones(5)))


def test_neighbour_agreement_tells_clustered_from_interleaved_labels():
    from sb3_silri.analysis.constraint import chance_agreement, neighbour_label_agreement, separation

    line = np.arange(8.0)[:, None]
    clustered = np.array([True, True, True, True, False, False, False, False])
    interleaved = np.array([True, False] * 4)
    # Two nearest of state 0 are 1 and 2; of state 3 they are 2 and 4 (tie with 1 and 5 broken by index order: 2, 4).
    agreement = neighbour_label_agreement(line, clustered, neighbours=2)
    assert agreement.tolist() == [1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 1.0, 1.0]
    # Alternating labels: a state's two nearest are its two other-labelled neighbours, except at the ends.
    assert neighbour_label_agreement(line, interleaved, neighbours=2).tolist() == [0.5, 0, 0, 0, 0, 0, 0, 0.5]
    assert chance_agreement(0.5) == pytest.approx(0.5)
    assert chance_agreement(0.1) == pytest.approx(0.82)
    lagrange = np.array([3.0, 1.0, 0.5, 0.5])
    assert separation(lagrange, np.array([True, True, False, False]), np.array([False, False, True, True])) == 4.0
    assert separation(lagrange, np.zeros(4, bool), np.ones(4, bool)) is None
    with pytest.raises(ValueError, match="neighbours=8"):
        neighbour_label_agreement(line, clustered, neighbours=8)


def test_lagrange_by_relative_slack_bins_at_the_edges():
    from sb3_silri.analysis.constraint import lagrange_by_relative_slack

    relative_slack = np.array([-0.9, -0.5, -0.2, 0.0, 0.3, 2.0, 5.0])
    lagrange = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0])
    rows = lagrange_by_relative_slack(lagrange, relative_slack)
    # Lower edges belong to their bin: −0.5 is "near, inside", 0 is "near, violated".
    assert [row["states"] for row in rows] == [1, 2, 2, 2]
    assert [row["lagrange"] for row in rows] == [0.0, 1.5, 3.5, 7.0]
    assert rows[0]["from"] == -math.inf and rows[-1]["to"] == math.inf
    assert lagrange_by_relative_slack(lagrange[:1], relative_slack[:1])[3] == {
        "from": 0.5,
        "to": math.inf,
        "states": 0,
        "lagrange": None,
    }


def test_issue_15_criteria_read_from_a_phase_summary():
    from sb3_silri.analysis.constraint import lambda_criteria

    def phase(lagrange: float, tolerance: float) -> dict[str, float]:
        return {"lagrange": lagrange, "tolerance": tolerance}

    summary = {
        "approach": phase(0.8, 0.6),
        "transport": phase(0.2, 0.3),
        "all": {"lagrange_where_violated": 0.9, "lagrange_where_satisfied": 0.3},
    }
    criteria = lambda_criteria(summary)
    assert criteria["violated_over_satisfied"] == pytest.approx(3.0) and criteria["a_passes"]
    assert (criteria["highest_lambda_phase"], criteria["tightest_bound_phase"]) == ("approach", "transport")
    assert not criteria["b_passes"]
    summary["transport"]["lagrange"] = 1.0
    summary["all"]["lagrange_where_satisfied"] = 0.31
    criteria = lambda_criteria(summary)
    assert criteria["b_passes"] and not criteria["a_passes"]
    summary["all"]["lagrange_where_violated"] = None  # no violated state at all
    assert lambda_criteria(summary)["violated_over_satisfied"] is None and not lambda_criteria(summary)["a_passes"]
    # The actor's multiplier max(0, λ + K_p·r) can be 0 on every satisfied state: the ratio is undefined, and (a)
    # holds, since any λ > 0 where violated is ≥ 3 × 0; with λ = 0 on both sides nothing separates and (a) fails.
    summary["all"].update(lagrange_where_violated=1.15, lagrange_where_satisfied=0.0)
    assert lambda_criteria(summary)["violated_over_satisfied"] is None and lambda_criteria(summary)["a_passes"]
    summary["all"]["lagrange_where_violated"] = 0.0
    assert not lambda_criteria(summary)["a_passes"]


def test_separation_is_undefined_where_the_satisfied_states_have_no_weight():
    from sb3_silri.analysis.constraint import separation

    lagrange = np.array([2.0, 1.0, 0.5, 0.5])
    violated = np.array([True, True, False, False])
    assert separation(lagrange, violated, ~violated) == pytest.approx(3.0)
    assert separation(np.array([2.0, 1.0, 0.0, 0.0]), violated, ~violated) is None
    assert separation(lagrange, np.zeros(4, bool), np.ones(4, bool)) is None


def test_constraint_by_phase_refuses_an_unknown_multiplier_before_any_rollout(tmp_path):
    from sb3_silri.analysis.constraint import constraint_by_phase

    with pytest.raises(ValueError, match="multiplier must be 'network' or 'actor'"):
        constraint_by_phase(tmp_path / "silri__FetchPush__unskilled__seed0", 1, 0, multiplier="effective")


def test_censored_rank_test_by_hand():
    from sb3_silri.analysis.metrics import censored_rank_test

    # Five seeds all faster than five others: U = 25, and only that split and its mirror are as extreme, 2 of C(10, 5).
    assert censored_rank_test([1, 2, 3, 4, 5], [6, 7, 8, 9, 10]) == (25.0, pytest.approx(2 / 252))
    assert censored_rank_test([6, 7, 8, 9, 10], [1, 2, 3, 4, 5]) == (0.0, pytest.approx(2 / 252))
    # "Not reached" is slower than any reached value, and two of them tie: 5 against (never, never) is 2 of 2 pairs;
    # never against never is half a pair.
    assert censored_rank_test([5], [None, None])[0] == 2.0
    assert censored_rank_test([None], [None]) == (0.5, 1.0)
    # Issue 15's skilled cell: the fifth variant against HIL-SERL (20 of 25 pairs; 38 of 252 splits as far out).
    fifth, hil_serl = [16321, 10171, 8357, 5234, 10769], [14939, 14326, 15724, 11689, 13398]
    assert censored_rank_test(fifth, hil_serl) == (20.0, pytest.approx(38 / 252))
    with pytest.raises(ValueError, match="seeds on both sides"):
        censored_rank_test([], [1.0])
    with pytest.raises(ValueError, match="compare fewer seeds"):
        censored_rank_test(list(range(11)), list(range(11)))


def _episodes(successes: list[int], human: list[int]) -> list[dict]:
    return [
        {
            "episode": i + 1,
            "env_steps": 50 * (i + 1),
            "wall_clock_s": 5.0 * (i + 1),
            "autonomous_success": float(s),
            "intervention_steps": h,
            "intervention_ratio": h / 50,
            "episode_length": 50,
            "success": 1.0,
            "lambda_mean": 0.0,
        }
        for i, (s, h) in enumerate(zip(successes, human, strict=True))
    ]


def test_human_steps_to_90_sum_the_operators_steps_up_to_the_first_full_window():
    from sb3_silri.analysis.metrics import human_steps_to_target

    # Episodes 1..8 succeed (no full window yet), 9..10 fail, 11.. succeed: the first full window at 90 % is
    # episodes 10..19 (index 18; 9 of 10); the human drove 30 steps in each of the first 10 episodes, 5 in 11..12.
    successes = [1] * 8 + [0, 0] + [1] * 12
    human = [30] * 10 + [5, 5] + [0] * 10
    assert human_steps_to_target(_episodes(successes, human)) == 30 * 10 + 5 + 5
    assert human_steps_to_target(_episodes([1] * 9, [0] * 9)) is None  # no full window


def test_human_effort_table_against_hil_serl_by_hand():
    from sb3_silri.analysis.tables import human_effort_table

    reached = [1] * 8 + [0, 0] + [1] * 12
    groups = {
        ("FetchReach", "hil_serl", "unskilled"): [
            {"episodes": _episodes(reached, [40] * 10 + [0] * 12), "budget": 2000} for _ in range(2)
        ],
        ("FetchReach", "silri", "unskilled"): [
            {"episodes": _episodes(reached, [10] * 10 + [0] * 12), "budget": 2000},
            {"episodes": _episodes(reached, [20] * 10 + [0] * 12), "budget": 2000},
        ],
    }
    lines = human_effort_table(groups)
    silri = next(line for line in lines if "| silri |" in line)
    # SiLRI: 100 and 200 human steps (median 150) against HIL-SERL's 400 and 400: 0.38; less effort in all 4 pairs,
    # and of the C(4, 2) = 6 splits only the observed one and its mirror are as extreme: p = 2/6.
    assert "| 150 [100, 200] |" in silri and "| 0.38 |" in silri and "4 of 4, p = 0.33" in silri
    hil_serl = next(line for line in lines if "| hil_serl |" in line)
    assert hil_serl.endswith("| – | – |")


def test_robustness_table_by_hand():
    from sb3_silri.analysis.tables import rq2_table

    groups = {
        ("FetchReach", "silri", "unskilled"): [
            {"robustness": {"without_disturbance": 1.0, "with_disturbance": None}},
            {"robustness": {"without_disturbance": 0.6, "with_disturbance": None}},
        ],
        ("FetchPush", "hil_serl", "skilled"): [
            {"robustness": {"without_disturbance": 0.8, "with_disturbance": 0.4}},
            {"robustness": {"without_disturbance": 0.6, "with_disturbance": 0.2}},
            {"robustness": {"without_disturbance": 1.0, "with_disturbance": 0.3}},
        ],
    }
    assert rq2_table(groups) == [
        "### RQ2: robustness (copilot-free trials per trained policy; the object is moved once per episode)",
        "",
        "| task | method | profile | success without disturbance | success with disturbance |",
        "|---|---|---|---|---|",
        "| FetchPush | hil_serl | skilled | 0.80 [0.60, 1.00] | 0.30 [0.20, 0.40] |",
        # FetchReach has no object to move: its trials with the disturbance are None, shown as none.
        "| FetchReach | silri | unskilled | 0.80 [0.60, 1.00] | – |",
    ]
