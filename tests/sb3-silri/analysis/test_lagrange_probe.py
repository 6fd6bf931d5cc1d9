"""Issue 15's probe of λ(s): the critic's counterfactual on hand-built critics, the trace's summaries on hand-built
traces, and the training callback on real runs (it must not change the run it probes)."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_silri import SiLRI
from sb3_silri.analysis.lagrange_probe import (
    PROBE_FIELDS,
    LagrangeProbe,
    critic_ascent,
    held_high_summary,
    human_states,
    load_states,
    longest_held_high,
    probe,
    save_states,
    tracking_agreement,
)


def test_critic_ascent_climbs_a_quadratic_to_its_peak_and_stops_at_the_box():
    peak = th.tensor([[0.3, -0.2], [2.0, 0.0]])  # the second state's peak lies outside the box

    def critic(actions):
        return -((actions - peak) ** 2).sum(dim=1)

    ended = critic_ascent(critic, th.zeros(2, 2), steps=100, step_length=0.01)
    # Normalised steps of 0.01: within one step of the peak, and clipped at the box edge on the way to (2, 0).
    assert th.allclose(ended[0], peak[0], atol=0.011)
    assert th.allclose(ended[1], th.tensor([1.0, 0.0]), atol=1e-6)
    # Each step moves at most α: 10 steps cannot get further than 0.1 from the start.
    assert float(critic_ascent(critic, th.zeros(2, 2), steps=10, step_length=0.01).norm(dim=1).max()) <= 0.1 + 1e-6


def _model_on_pendulum() -> SiLRI:
    env = gym.make("Pendulum-v1", max_episode_steps=20)
    model = SiLRI("MlpPolicy", env, learning_starts=10, seed=0, constraint="spread", lagrange_update="dual_ascent")
    model.add_demonstration(np.zeros((21, 3), np.float32), np.full((20, 1), 0.5, np.float32), np.zeros(20), np.zeros(20, bool))
    return model


@pytest.mark.slow
def test_probe_reads_the_models_own_constraint_and_a_critic_that_pulls_outward():
    model = _model_on_pendulum()
    model.learn(40)
    obs = np.random.default_rng(0).normal(size=(16, 3)).astype(np.float32)
    values = probe(model, obs, ascent_steps=5, ascent_step_length=0.05)
    tensor = th.as_tensor(obs)
    with th.no_grad():
        actions = model.actor(tensor)
        mean, std = model.behavior(tensor)
        bound = model.constraint.tolerance(std)
        relative = (((actions - mean) ** 2).sum(dim=1, keepdim=True) - bound) / bound
    np.testing.assert_allclose(values["relative_slack"], relative.reshape(-1).numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(values["lagrange"], model.lagrange(tensor).detach().reshape(-1).numpy(), rtol=1e-6)
    # A critic that rises along +a everywhere: the pull along (π − μβ) is +|gradient| where π > μβ, − where π < μβ.
    for critic in (model.critic, model.policy.critic):
        critic.q_networks = th.nn.ModuleList([_Linear(), _Linear()])
    values = probe(model, obs, ascent_steps=5, ascent_step_length=0.05)
    np.testing.assert_allclose(values["critic_outward_pull"], np.sign((actions - mean).reshape(-1).numpy()), atol=1e-5)


class _Linear(th.nn.Module):
    """Q(s, a) = a (the last input column, the action of Pendulum)."""

    def forward(self, joined):
        return joined[:, -1:]


def test_held_high_summary_counts_the_states_and_shares_by_hand():
    values = {key: np.zeros(5) for key in PROBE_FIELDS}
    values["relative_slack"] = np.array([-0.8, -0.9, -0.6, -0.2, 0.4])
    values["lagrange"] = np.array([0.5, 0.9, 0.1, 0.8, 0.8])
    values["critic_relative_slack"] = np.array([1.0, -0.1, 2.0, 3.0, 3.0])
    values["critic_outward_pull"] = np.array([0.2, 0.4, 0.0, 0.0, 0.0])
    phases = np.array(["a", "a", "a", "b", "b"])
    summary = held_high_summary(values, phases)
    # States 0 and 1 are clearly satisfied with λ ≥ 0.3; state 2 is clearly satisfied with low λ; 3, 4 are neither.
    assert summary["a"]["clearly_satisfied_held_high"] == 2 and summary["a"]["held_high_critic_leaves_bound"] == 0.5
    assert summary["a"]["held_high_outward_pull_median"] == pytest.approx(0.3)
    assert summary["a"]["low_critic_leaves_bound"] == 1.0
    assert summary["b"]["clearly_satisfied_held_high"] == 0 and summary["b"]["held_high_critic_leaves_bound"] is None
    assert summary["all"]["states"] == 5


def test_tracking_agreement_and_longest_run_by_hand():
    # State 0 follows its own requests (down, down, up); state 1 goes up while asked down; state 2 sits at the floor
    # when asked down (left out) and makes one clear request it follows; state 3 never asks clearly (|r| ≤ 0.5).
    lagrange = np.array([[0.9, 0.5, 0.001, 0.3], [0.7, 0.6, 0.001, 0.2], [0.5, 0.7, 0.001, 0.3], [0.6, 0.8, 0.2, 0.4]])
    slack = np.array([[-0.8, -0.9, -0.7, 0.1], [-0.7, -0.9, -0.7, -0.2], [0.6, -0.9, 0.9, 0.3], [0.0, 0.0, 0.0, 0.0]])
    # Counted: state 0 three times (all followed), state 1 three times (none), state 2 once at t=2 (followed).
    assert tracking_agreement(lagrange, slack, 0.001, 10.0) == pytest.approx(4 / 7)
    assert tracking_agreement(lagrange[:, 3:], slack[:, 3:], 0.001, 10.0) is None
    # Persistent requests only: state 0's at t = 0 (−0.8 then −0.7) but not at t = 1 (−0.7 then +0.6, a flip), state 1's
    # at t = 0 and 1, state 2's none (at t = 2 the next probe's r is 0); followed 1 of 3.
    assert tracking_agreement(lagrange, slack, 0.001, 10.0, persistent=True) == pytest.approx(1 / 3)
    # The run's own floor decides what cannot go down: at 0.5 (λ ≤ 0.75 stuck when asked down) state 0's request at
    # t = 1 and all of state 1's are left out; followed: state 0 at t = 0 and 2, state 2 at t = 2.
    assert tracking_agreement(lagrange, slack, 0.5, 10.0) == pytest.approx(3 / 3)
    # And its ceiling what cannot go up: at 0.5, state 0's request up at t = 2 (λ = 0.5) is left out; 3 of 6 followed.
    assert tracking_agreement(lagrange, slack, 0.001, 0.5) == pytest.approx(3 / 6)
    # Held high (r < −0.5 and λ ≥ 0.3): state 0 at t = 0, 1; state 1 at t = 0, 1, 2; never for states 2 and 3.
    np.testing.assert_array_equal(longest_held_high(lagrange, slack), [2, 3, 0, 0])


@pytest.mark.slow
def test_probe_callback_traces_fetch_reach_and_leaves_the_run_unchanged(tmp_path):
    from silri_envs.copilots.simulated import SimulatedCopilot
    from silri_envs.record import record_demonstrations

    raw_obs, phases = human_states("FetchReach", "unskilled", episodes=2, seed=5)
    # The human's episodes end at success, so two of them hold a few dozen states, every one with its phase.
    assert set(raw_obs) == {"observation", "achieved_goal", "desired_goal"}
    assert len(phases) == len(raw_obs["observation"]) > 2 and set(phases) <= {"reach", "align"}
    save_states(tmp_path / "states.npz", raw_obs, phases)
    loaded, loaded_phases = load_states(tmp_path / "states.npz")
    np.testing.assert_array_equal(loaded["observation"], raw_obs["observation"])
    np.testing.assert_array_equal(loaded_phases, phases)

    def run(callback):
        task = "silri/FetchReach-v0"
        env = VecNormalize(
            DummyVecEnv([lambda: gym.make(task, copilot_profile="unskilled", gating="sop", copilot_seed=1)]),
            norm_reward=False,
            gamma=0.97,
        )
        model = SiLRI(
            "MultiInputPolicy",
            env,
            learning_starts=0,
            seed=0,
            constraint="spread",
            lagrange_update="dual_ascent",
            behavior_kwargs=dict(pretrain_steps=20),
            actor_pretrain_steps=20,
        )
        demo_env = gym.make(task, copilot=SimulatedCopilot("FetchReach", "unskilled", "always", seed=0))
        model.add_demonstrations(record_demonstrations(demo_env, n_episodes=2, seed=0))
        return model.learn(120, callback=callback)

    output = tmp_path / "trace.npz"
    probed = run(LagrangeProbe(str(tmp_path / "states.npz"), str(output), every=50, ascent_steps=5))
    plain = run(None)
    for (name, a), (_, b) in zip(probed.policy.state_dict().items(), plain.policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name
    with np.load(output) as trace:
        # Probes at 50 and 100 env steps and at the end (120); β is fitted from the first step on.
        np.testing.assert_array_equal(trace["env_steps"], [50, 100, 120])
        assert (trace["lagrange_floor"], trace["lagrange_ceiling"]) == (
            plain.lagrange_update.floor,
            plain.lagrange_update.ceiling,
        )
        assert trace["lagrange"].shape == (3, len(phases)) and np.isfinite(trace["critic_relative_slack"]).all()
        # The last probe is the trained model on the states as its normaliser sees them now.
        last = probe(plain, plain.get_vec_normalize_env().normalize_obs(raw_obs), 5, 0.04)
        np.testing.assert_allclose(trace["lagrange"][-1], last["lagrange"], rtol=1e-6)
        np.testing.assert_allclose(trace["critic_relative_slack"][-1], last["critic_relative_slack"], rtol=1e-5, atol=1e-6)


def test_probe_callback_refuses_bad_settings(tmp_path):
    save_states(tmp_path / "states.npz", np.zeros((3, 3), np.float32), np.array(["a", "a", "a"]))
    with pytest.raises(ValueError, match="every must be at least 1"):
        LagrangeProbe(str(tmp_path / "states.npz"), str(tmp_path / "out.npz"), every=0)
