"""The real-time recorder against a fake clock and a fake process table: periods, minutes to 90 %, the operator's
minutes, and the refusal of a run whose machine was busy."""

import itertools

import gymnasium as gym
import numpy as np
import pytest

from sb3_silri.analysis.real_time import collapsed, compare, merge_rows, summarize_run, time_to_target
from sb3_silri.distributed.real_time import EpisodeClock, MachineMonitor, descendants
from silri_envs.info_keys import EPISODE_STATS


class ScriptedTask(gym.Env):
    """Episodes of given lengths and outcomes, with the intervention wrapper's final statistics."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Box(-1, 1, (1,))

    def __init__(self, episodes: list[tuple[int, int, bool]]):
        self.episodes = iter(episodes)  # (steps, human steps, success)

    def reset(self, *, seed=None, options=None):
        self.length, self.human, self.success = next(self.episodes)
        self.t = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        info = {}
        done = self.t == self.length
        if done:
            info[EPISODE_STATS] = {
                "steps": self.length,
                "intervention_steps": self.human,
                "intervention_ratio": self.human / self.length,
                "success": self.success,
                "autonomous_success": self.success and self.human == 0,
            }
        return np.zeros(1, dtype=np.float32), 0.0, done, False, info


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _drive(env: EpisodeClock, clock: FakeClock, n_episodes: int, period: float) -> None:
    for _ in range(n_episodes):
        env.reset()
        done = False
        while not done:
            clock.now += period
            _, _, done, _, _ = env.step(np.zeros(1))


def test_episode_clock_times_from_the_start_of_online_training():
    clock = FakeClock()
    env = EpisodeClock(ScriptedTask([(5, 5, True), (3, 0, False), (4, 1, True), (2, 0, True)]), clock=clock)
    _drive(env, clock, 1, 0.1)  # before start(): a demonstration-time episode, not recorded
    assert env.rows == []
    env.start()
    _drive(env, clock, 3, 0.1)
    assert [row["env_steps"] for row in env.rows] == [3, 7, 9]
    assert [round(row["wall_clock_s"], 6) for row in env.rows] == [0.3, 0.7, 0.9]
    assert [row["autonomous_success"] for row in env.rows] == [0.0, 0.0, 1.0]
    assert [row["intervention_steps"] for row in env.rows] == [0, 1, 0]


def _rows(successes: list[int], human: list[int], seconds_per_episode: float = 6.0) -> list[dict]:
    return [
        {
            "episode": i + 1,
            "wall_clock_s": seconds_per_episode * (i + 1),
            "env_steps": 50 * (i + 1),
            "autonomous_success": float(s),
            "intervention_steps": h,
            "n_critic_updates": 400 * (i + 1),
            "n_updates": 200 * (i + 1),
        }
        for i, (s, h) in enumerate(zip(successes, human, strict=True))
    ]


def test_minutes_to_90_is_the_first_full_window_and_counts_the_operators_steps():
    # Eight successes first: their partial windows are at 100 % but no full window is; then seven failures, then
    # successes from episode 16 on: the first full window at 90 % is episodes 15..24 (one failure, nine successes).
    successes = [1] * 8 + [0] * 7 + [1] * 10
    human = [10] * 10 + [20] * 5 + [0] * 10
    rows = _rows(successes, human)
    result = time_to_target(rows, control_period=0.1)
    assert result["env_steps"] == 50 * 24
    assert result["minutes"] == pytest.approx(6.0 * 24 / 60)
    assert result["human_minutes"] == pytest.approx((10 * 10 + 20 * 5) * 0.1 / 60)
    assert result["critic_updates_per_env_step"] == pytest.approx(8.0)
    never = time_to_target(_rows([1] * 8 + [0] * 4, [0] * 12), control_period=0.1)
    assert never == {"minutes": None, "human_minutes": None, "env_steps": None, "critic_updates_per_env_step": None}


def test_summary_reports_the_update_to_data_ratio_reached():
    summary = summarize_run(_rows([1] * 12, [0] * 12), control_period=0.1)
    assert summary["critic_updates_per_env_step"] == pytest.approx(8.0)
    assert summary["learner_steps_per_env_step"] == pytest.approx(4.0)
    assert summary["episodes"] == 12 and summary["final_autonomous_success"] == 1.0
    assert summary["minutes"] == pytest.approx(1.2)


def test_a_collapse_is_a_run_that_reached_90_percent_and_ended_below_half():
    reached_then_lost = summarize_run(_rows([1] * 12 + [0] * 6, [0] * 18), control_period=0.1)
    assert reached_then_lost["to_target"]["minutes"] is not None
    assert reached_then_lost["final_autonomous_success"] == pytest.approx(0.4)  # the last 10: four successes
    assert collapsed(reached_then_lost)
    assert not collapsed(reached_then_lost, below=0.4)  # 0.4 is not below 0.4
    held = summarize_run(_rows([1] * 12 + [0] * 5, [0] * 17), control_period=0.1)
    assert held["final_autonomous_success"] == pytest.approx(0.5) and not collapsed(held)
    never_reached = summarize_run(_rows([1] * 8 + [0] * 10, [0] * 18), control_period=0.1)
    assert never_reached["final_autonomous_success"] == 0.0 and not collapsed(never_reached)


def test_merge_takes_the_learner_counters_in_episode_order():
    merged = merge_rows([{"episode": 1}, {"episode": 2}], [{"n_updates": 5}, {"n_updates": 9}, {"n_updates": 11}])
    assert merged == [{"episode": 1, "n_updates": 5}, {"episode": 2, "n_updates": 9}]


def test_compare_gives_censored_medians_and_the_exact_rank_test():
    def run(minutes):
        return {"to_target": {"minutes": minutes, "human_minutes": None if minutes is None else minutes / 10}}

    result = compare([run(2.0), run(3.0), run(4.0)], [run(5.0), run(6.0), run(None)], "minutes")
    assert result["first"] == 3.0 and result["second"] == 6.0 and result["ratio"] == 0.5
    assert result["first_faster_pairs"] == 9.0 and result["pairs"] == 9
    assert result["p"] == pytest.approx(2 / 20)  # two of the C(6, 3) = 20 splits are as extreme
    assert compare([run(None)] * 3, [run(1.0)] * 3, "minutes")["ratio"] is None


class FakeMachine:
    """A process table: this run (pid 10 and its children 11, 12), and a stranger (pid 99)."""

    def __init__(self):
        self.cpu = {10: 0.0, 11: 0.0, 12: 0.0, 99: 0.0}
        self.stolen = 0.0
        self.clock = FakeClock()

    def parents(self):
        return {10: 1, 11: 10, 12: 11, 99: 1}

    def advance(self, seconds: float, own: float, stranger: float, steal: float = 0.0) -> None:
        self.clock.now += seconds
        self.stolen += steal * seconds
        self.cpu[11] += own * seconds
        self.cpu[99] += stranger * seconds

    def monitor(self) -> MachineMonitor:
        return MachineMonitor(
            own_root=10,
            clock=self.clock,
            cpu_seconds=lambda: dict(self.cpu),
            parents=self.parents,
            load_average=lambda: 1.5,
            steal_seconds=lambda: self.stolen,
        )


def test_descendants_follow_the_process_tree():
    assert descendants(10, FakeMachine().parents()) == {10, 11, 12}


def _verdict(seconds: int, own: float, stranger, steal: float = 0.0) -> dict:
    """:param stranger: The other process's cores in each second :return: The monitor's verdict over the run"""
    machine = FakeMachine()
    monitor = machine.monitor()
    monitor.sample()
    for second in range(seconds):
        machine.advance(1.0, own=own, stranger=stranger(second), steal=steal)
        monitor.sample()
    return monitor.verdict()


def test_an_idle_machine_is_counted():
    verdict = _verdict(100, own=1.9, stranger=lambda second: 0.02)
    assert not verdict["busy"] and "reason" not in verdict
    assert verdict["other_cores_mean"] == pytest.approx(0.02)
    assert verdict["own_cores_mean"] == pytest.approx(1.9)
    assert verdict["samples"] == 100


def test_a_run_that_shared_the_machine_is_refused_with_its_reason():
    # 90 quiet seconds, then ten in which another job took a whole core: 10 % of the seconds over half a core.
    verdict = _verdict(100, own=1.9, stranger=lambda second: 1.0 if second >= 90 else 0.0)
    assert verdict["busy"]
    assert "more than 0.5 core in 10% of the seconds" in verdict["reason"]
    assert "on average" not in verdict["reason"]  # 0.1 cores on average is under the mean limit


def test_a_steady_stranger_is_refused_on_its_mean():
    assert "took 0.30 cores on average" in _verdict(50, own=1.0, stranger=lambda second: 0.3)["reason"]


def test_a_host_that_took_the_cores_is_refused_on_steal():
    # No process of the machine is busy; the hypervisor gave a third of a core to other guests all run long.
    verdict = _verdict(60, own=1.0, stranger=lambda second: 0.0, steal=0.35)
    assert verdict["steal_cores_mean"] == pytest.approx(0.35)
    assert verdict["busy"] and verdict["reason"] == "the hypervisor took 0.35 cores on average (steal; limit 0.2)"
    assert not _verdict(60, own=1.0, stranger=lambda second: 0.0, steal=0.1)["busy"]


def test_no_samples_is_refused():
    assert MachineMonitor().verdict() == {"busy": True, "reason": "no machine samples were taken", "samples": 0}


def test_the_monitor_reads_this_machines_processes():
    # The real /proc: this test process is its own run, so its own CPU is counted as the run's.
    monitor = MachineMonitor(period=0.05)
    monitor.start()
    sum(i * i for i in itertools.islice(itertools.count(), 2_000_000))
    monitor.stop()
    verdict = monitor.verdict()
    assert verdict["samples"] >= 2 and verdict["own_cores_mean"] > 0.2


def test_copilot_free_trials_run_the_final_policy_without_the_human():
    import importlib.util
    import pathlib
    import types

    import silri_envs  # noqa: F401
    from sb3_silri import HGDAgger

    path = pathlib.Path(__file__).resolve().parents[3] / "benchmarks" / "real_time.py"
    spec = importlib.util.spec_from_file_location("real_time_benchmark", path)
    benchmark = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(benchmark)
    env_kwargs = {"copilot_profile": "unskilled", "gating": "sop"}
    model = HGDAgger("MultiInputPolicy", gym.make("silri/FetchReach-v0", copilot_profile=None), seed=0)
    actor = types.SimpleNamespace(model=model, normalizer=None, version=7)
    trials = benchmark.copilot_free_trials(actor, "silri/FetchReach-v0", env_kwargs, 2, seed=0)
    assert trials["episodes"] == 2 and trials["policy_version"] == 7 and trials["success_rate"] in (0.0, 0.5, 1.0)
    skipped = benchmark.copilot_free_trials(actor, "gym_hil/PandaPickCube-v0", env_kwargs, 2, seed=0)
    assert skipped["success_rate"] is None and "no copilot-free form" in skipped["reason"]
