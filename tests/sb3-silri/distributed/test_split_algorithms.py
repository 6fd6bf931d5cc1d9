"""Every algorithm of the package through the actor–learner split, in one process (no Ray): the learner
trains it from the actor's chunks and the actor runs the parameters it publishes."""

import functools

import numpy as np
import pytest

from conftest import InProcessLink
from sb3_silri import HILSERL, ConRFT, HGDAgger, SiLRI
from sb3_silri.distributed.actor import RobotActor
from sb3_silri.distributed.learner import Learner
from sb3_silri.distributed.ray_backend import model_factory
from silri_envs import make_task

MAKE_ENV = functools.partial(make_task, "FetchReach", copilot_profile="unskilled", gating="distance", copilot_seed=0)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", [SiLRI, HGDAgger, HILSERL, ConRFT], ids=lambda algorithm: algorithm.__name__)
def test_each_algorithm_learns_through_the_split(algorithm, tmp_path):
    kwargs = dict(policy="MultiInputPolicy", learning_starts=0, buffer_size=2_000, intervention_buffer_size=1_000, seed=0)
    if algorithm is ConRFT:
        kwargs["offline_steps"] = 20
    make_model = model_factory(algorithm, **kwargs)
    env = MAKE_ENV()
    learner = Learner(
        make_model,
        env.observation_space,
        env.action_space,
        str(tmp_path),
        checkpoint_every=50,
        normalize={"norm_obs": True, "norm_reward": False},
        max_updates_per_transition=1.0,
    )
    try:
        actor = RobotActor(
            MAKE_ENV,
            make_model,
            InProcessLink(learner),
            control_hz=200,
            chunk_size=25,
            sync_period=0.2,
            keep_log=True,
            normalize={"norm_obs": True, "norm_reward": False},
        )
        counters = actor.run(150, seed=0)
        stats = learner.stats()
        assert counters["steps"] == counters["stored_transitions"] == stats["num_timesteps"] == 150
        assert 0 < stats["n_updates"] <= 150 and counters["parameter_updates"] >= 1
        report = actor.report()
        assert stats["intervention_buffer"] == report["intervened"].sum() > 0
        # The actor's policy is the learner's, as published.
        version, parameters = learner.get_parameters(-1)
        if version == actor.version:
            policy = {k: v for k, v in parameters.items() if not k.startswith("obs_rms/")}
            for key, value in policy.items():
                np.testing.assert_array_equal(report["policy_parameters"][key], value)
    finally:
        learner.stop()


def test_the_actors_calls_do_not_wait_for_a_training_burst_or_a_checkpoint(tmp_path):
    import threading

    from sb3_silri.distributed.chunks import TransitionChunk

    env = MAKE_ENV()
    make_model = model_factory(SiLRI, policy="MultiInputPolicy", learning_starts=0, buffer_size=500, seed=0)
    learner = Learner(make_model, env.observation_space, env.action_space, str(tmp_path), checkpoint_every=10**6)
    try:
        obs, _ = env.reset(seed=0)
        chunk = TransitionChunk("actor-0", 1)
        next_obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        chunk.append(obs, env.action_space.sample(), next_obs, float(reward), terminated, truncated, info)
        answers = {}
        with learner._lock:  # what a long burst or a checkpoint holds
            caller = threading.Thread(
                target=lambda: answers.update(inserted=learner.insert(chunk), parameters=learner.get_parameters(-1))
            )
            caller.start()
            caller.join(timeout=5)
            assert not caller.is_alive(), "insert / get_parameters waited for the model lock"
        assert answers["inserted"] is True and answers["parameters"][1] is not None
        # Accepted is stored before anything reads the buffers, and a resend is still a duplicate.
        assert learner.stats()["num_timesteps"] == 1
        assert learner.insert(chunk) is False
    finally:
        learner.stop()


def test_the_learner_stores_takeovers_through_the_models_own_writer_and_keeps_conrfts_returns(tmp_path):
    """The learner writes D_I with the same method as the synchronous loop: a takeover that wraps around onto a
    demonstration row of ConRFT clears that row's Monte-Carlo return, as it does without the split."""
    from sb3_silri.distributed.chunks import TransitionChunk
    from silri_envs.info_keys import INTERVENE_ACTION, INTERVENED

    env = MAKE_ENV()
    make_model = model_factory(
        ConRFT,
        policy="MultiInputPolicy",
        learning_starts=0,
        buffer_size=500,
        intervention_buffer_size=8,
        offline_steps=5,  # what is stored is under test, not the offline stage (2,000 steps by default)
        seed=0,
    )
    learner = Learner(make_model, env.observation_space, env.action_space, str(tmp_path), checkpoint_every=10**6)
    try:
        model = learner.model
        obs, _ = env.reset(seed=0)
        episode_obs = {key: np.stack([value] * 9) for key, value in obs.items()}
        actions = np.zeros((8, *env.action_space.shape), np.float32)
        model.add_demonstration(episode_obs, actions, np.full(8, -1.0), np.zeros(8, bool))
        assert model.intervention_buffer.full and np.all(np.isfinite(model.mc_returns))
        chunk = TransitionChunk("actor-0", 1)
        for step in range(3):
            human = np.full(env.action_space.shape, 0.5, np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(human)
            info = {INTERVENED: step != 1, INTERVENE_ACTION: human} if step != 1 else {INTERVENED: False}
            chunk.append(obs, np.zeros_like(human), next_obs, float(reward), terminated, truncated, info)
            obs = next_obs
        assert learner.insert(chunk) is True
        learner.stats()  # waits until the queued chunk is stored
        # Two takeovers overwrote rows 0 and 1 (the buffer had wrapped); the other demonstration rows keep their returns.
        assert model.n_intervened_transitions == 2
        assert np.all(np.isneginf(model.mc_returns[:2])) and np.all(np.isfinite(model.mc_returns[2:]))
        np.testing.assert_allclose(model.intervention_buffer.actions[:2, 0], np.stack([model.policy.scale_action(human)] * 2))
    finally:
        learner.stop()


def test_the_learner_stores_camera_takeovers_as_references_to_the_frame_once_buffer(tmp_path):
    """Through the split, a frame-once D_R makes D_I refer to its frames, and D_I samples what a copying D_I samples."""
    import gymnasium as gym
    import torch as th

    from sb3_silri.common.frame_buffer import FrameOnceDictReplayBuffer, FrameSharingInterventionBuffer
    from sb3_silri.distributed.chunks import TransitionChunk
    from silri_envs.info_keys import INTERVENE_ACTION, INTERVENED

    env = gym.make("silri/FetchReachImage-v0", image_size=48, copilot_profile=None, time_limit=4)
    common = dict(
        policy="MultiInputPolicy", buffer_size=20, intervention_buffer_size=10, policy_kwargs=dict(net_arch=[8]), seed=0
    )
    learners = [
        # No update budget: nothing trains, so nothing draws from the random generators beside the sampling below.
        Learner(make, env.observation_space, env.action_space, str(tmp_path / name), max_updates_per_transition=0.0)
        for name, make in (
            ("copying", model_factory(SiLRI, **common)),
            ("sharing", model_factory(SiLRI, replay_buffer_class=FrameOnceDictReplayBuffer, **common)),
        )
    ]
    try:
        obs, _ = env.reset(seed=0)
        chunk = TransitionChunk("actor-0", 1)
        for step in range(6):
            action = np.full(env.action_space.shape, 0.2 * (step - 2), np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            info = {INTERVENED: True, INTERVENE_ACTION: action} if step in (0, 2, 3, 5) else {INTERVENED: False}
            chunk.append(obs, np.zeros_like(action), next_obs, float(reward), terminated, truncated, info)
            obs = env.reset()[0] if terminated or truncated else next_obs
        for learner in learners:
            assert learner.insert(chunk) is True
            learner.stats()  # stores the queued chunk
        copying, sharing = (learner.model.intervention_buffer for learner in learners)
        assert isinstance(sharing, FrameSharingInterventionBuffer) and len(sharing.references) == 4 == copying.size()
        rows = np.arange(copying.size())
        np.random.seed(0)
        expected = copying._get_samples(rows)
        np.random.seed(0)
        got = sharing._get_samples(rows)
        for key in expected.observations:
            assert th.equal(expected.observations[key], got.observations[key]), key
            assert th.equal(expected.next_observations[key], got.next_observations[key]), key
    finally:
        for learner in learners:
            learner.stop()


def quickly_publishing_silri(pretrain_steps: int):
    """:return: A SiLRI factory with short pre-training: its learner publishes within a run's first seconds"""
    return model_factory(
        SiLRI, policy="MultiInputPolicy", learning_starts=0, buffer_size=2_000, seed=0,
        behavior_kwargs=dict(pretrain_steps=pretrain_steps), actor_pretrain_steps=pretrain_steps,
    )  # fmt: skip


@pytest.mark.slow
def test_the_split_learner_measures_its_health_per_episode_with_the_churn_per_publication(tmp_path):
    env = MAKE_ENV()
    make_model = quickly_publishing_silri(20)
    learner = Learner(make_model, env.observation_space, env.action_space, str(tmp_path), checkpoint_every=10**6)
    try:
        actor = RobotActor(MAKE_ENV, make_model, InProcessLink(learner), control_hz=100, chunk_size=25, sync_period=0.1)

        def two_churned_episodes() -> bool:
            # Publications follow the learner's pace, not the env's: a slow host may need more env steps for two.
            # Read without the model lock (a list only appended to), so the control loop never waits on a burst.
            entries = learner.callback.health_history
            return actor.counters["steps"] >= 600 and sum("policy_churn_per_publication" in e for e in entries) >= 2

        actor.run(5_000, seed=0, stop=two_churned_episodes)
        health = learner.health()
    finally:
        learner.stop()
    steps = [entry["env_steps"] for entry in health]
    assert len(health) == learner.stats()["episodes"] >= 8  # FetchReach's episodes: 50 steps, or fewer on a success
    assert steps == sorted(steps) and steps[-1] <= 5_000
    assert "q_minus_return" in health[-1] and "lambda_mean" in health[-1]
    churned = [entry["policy_churn_per_publication"] for entry in health if "policy_churn_per_publication" in entry]
    assert churned and all(value >= 0.0 for value in churned) and max(churned) > 0.0
    assert (tmp_path / "learner_health.jsonl").read_text().count("\n") == len(health)


@pytest.mark.slow
def test_without_the_episode_sync_the_policy_lags_by_the_sync_period_alone(tmp_path):
    env = MAKE_ENV()
    make_model = quickly_publishing_silri(5)
    loads = {}
    for each_episode, sync_period in ((True, 1000.0), (False, 1000.0), (False, 0.1)):
        learner = Learner(make_model, env.observation_space, env.action_space, str(tmp_path / f"{each_episode}{sync_period}"))
        try:
            actor = RobotActor(
                MAKE_ENV, make_model, InProcessLink(learner), control_hz=100, chunk_size=25,
                sync_period=sync_period, sync_each_episode=each_episode,
            )  # fmt: skip
            if sync_period == 1000.0 and not each_episode:
                loads[each_episode, sync_period] = actor.run(400, seed=0)["parameter_updates"]
            else:
                # Publications follow the learner's pace: a slow host may need more than 400 env steps for two.
                def two_loads(actor=actor) -> bool:
                    return actor.counters["steps"] >= 400 and actor.counters["parameter_updates"] >= 2

                loads[each_episode, sync_period] = actor.run(5_000, seed=0, stop=two_loads)["parameter_updates"]
        finally:
            learner.stop()
    # 400 steps are at least 8 episodes of FetchReach: fetched at their ends, or only by the clock.
    assert loads[True, 1000.0] >= 2
    assert loads[False, 1000.0] <= 1  # the fetch when the run starts, at most
    assert loads[False, 0.1] >= 2
