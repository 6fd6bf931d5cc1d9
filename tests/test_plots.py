"""Plots from the metrics CSVs that real (short) runs wrote."""

import gymnasium as gym
import numpy as np
import pytest

from conftest import ScheduledCopilot
from sb3_silri import SiLRI
from sb3_silri.common.callbacks import HILMetricsCallback
from sb3_silri.plots import main, method_name, sliding_mean
from silri_envs.wrappers import InterventionWrapper


def test_sliding_mean_is_each_episode_and_its_predecessors():
    np.testing.assert_allclose(sliding_mean(np.array([1.0, 0.0, 0.0, 1.0]), window=2), [1.0, 0.5, 0.0, 0.5])


def test_per_run_and_comparison_figures(tmp_path, capsys):
    for folder, steps in (("silri_1", {0, 1}), ("silri_2", {0}), ("bc_1", {0, 1, 2})):
        env = InterventionWrapper(gym.make("Pendulum-v1", max_episode_steps=10), ScheduledCopilot(steps, np.ones(1)))
        callback = HILMetricsCallback(csv_path=str(tmp_path / "runs" / folder / "hil_metrics.csv"))
        SiLRI("MlpPolicy", env, learning_starts=15, behavior_update_interval=2, seed=0).learn(60, callback=callback)
    main([str(tmp_path / "runs"), "--output", str(tmp_path / "plots")])
    written = capsys.readouterr().out
    for name in ("silri_1", "silri_2", "bc_1", "comparison"):
        png = tmp_path / "plots" / f"{name}.png"
        assert png.stat().st_size > 10_000 and str(png) in written
    assert method_name(tmp_path / "runs" / "silri_2" / "hil_metrics.csv") == "silri"
    with pytest.raises(FileNotFoundError, match=r"no hil_metrics\.csv under"):
        main([str(tmp_path / "plots")])
