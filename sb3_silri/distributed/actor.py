"""The actor side: steps the robot at a fixed control rate with the latest policy and the human copilot, and
streams what happened to the learner."""

import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_silri.distributed.chunks import TransitionChunk, pack_statistics, unpack_statistics
from sb3_silri.distributed.learner import learner_env
from sb3_silri.distributed.link import (
    LearnerLink,
    LearnerUnavailable,
    exploration_action,
    request_realtime_priority,
    wait_until,
)
from sb3_silri.distributed.spool import ActorSpool
from silri_envs.info_keys import INTERVENED


class RobotActor:
    """
    Runs the robot: one env step per control period (``control_hz``) with the current policy, the copilot's
    takeovers coming through the env's intervention wrapper. Each finished episode, and every ``chunk_size``
    steps of a long one, becomes a numbered :class:`TransitionChunk` in the outbox; the outbox is sent in
    order and a chunk leaves it only when the learner confirms it is in a checkpoint, so a learner crash
    loses nothing the actor recorded. With a ``spool_dir`` every step is also on disk until then, and a
    restarted actor sends what its killed predecessor left there before its own steps. New parameters are
    fetched after every episode and every ``sync_period`` seconds.

    When the learner stops answering, the actor ends the episode, calls ``hold()`` on the env if it has one
    (a robot stops and keeps its pose), and retries every ``retry_period`` seconds until the learner is back.

    :param make_env: Builds the env (on the robot's computer)
    :param make_model: Builds a model of the learner's class from the env (the actor uses its policy only)
    :param link: The connection to the learner
    :param actor_id: This actor's name (unique per learner)
    :param incarnation: This run of the actor (None: a fresh random one). The learner numbers chunks per
        incarnation, so a restarted actor's chunks are never taken for its predecessor's
    :param spool_dir: Folder on the actor's disk that holds every step until a learner checkpoint does (one per
        ``actor_id``; None keeps them in memory only, and a kill of the actor's process loses them)
    :param control_hz: Control rate
    :param chunk_size: Longest chunk, in steps
    :param sync_period: Seconds between parameter fetches within an episode
    :param sync_each_episode: Whether the actor also fetches at the end of every episode; False leaves the policy's lag
        to ``sync_period`` alone (to measure what the lag costs)
    :param retry_period: Seconds between reconnection attempts
    :param keep_log: Keep every recorded chunk for :meth:`report` (tests, debugging); off on a long run,
        where it would grow without bound
    :param normalize: The learner's VecNormalize arguments, or None: the policy then sees observations scaled
        by the statistics the learner publishes (the chunks carry them unscaled)
    :param realtime_priority: Run the control loop's thread at ``SCHED_FIFO`` priority 10 where the OS permits it
        (Linux, with CAP_SYS_NICE or an rtprio limit): the learner's processes cannot then delay a control period.
        What the OS allowed is in :attr:`scheduling`
    :param spin_seconds: The last part of each wait is spent polling the clock instead of sleeping: an OS sleep
        can end milliseconds late on a loaded machine
    """

    def __init__(
        self,
        make_env: Callable[[], gym.Env],
        make_model: Callable[[gym.Env], Any],
        link: LearnerLink,
        actor_id: str = "actor-0",
        incarnation: str | None = None,
        spool_dir: str | None = None,
        control_hz: float = 10.0,
        chunk_size: int = 50,
        sync_period: float = 2.0,
        sync_each_episode: bool = True,
        retry_period: float = 0.5,
        keep_log: bool = False,
        normalize: dict[str, Any] | None = None,
        realtime_priority: bool = False,
        spin_seconds: float = 0.002,
    ):
        th.set_num_threads(1)
        self.env = make_env()
        self.model = make_model(self.env)
        self.normalizer = None
        if normalize is not None:
            # The learner's normaliser, without its statistics until the first parameters arrive.
            self.normalizer = learner_env(self.env.observation_space, self.env.action_space, normalize)
            self.normalizer.training = False
        self.link = link
        self.actor_id = actor_id
        self.incarnation = incarnation if incarnation is not None else uuid.uuid4().hex[:12]
        self.spool = ActorSpool(spool_dir) if spool_dir is not None else None
        self.period = 1.0 / control_hz
        self.chunk_size = chunk_size
        self.sync_period = sync_period
        self.sync_each_episode = sync_each_episode
        self.retry_period = retry_period
        self.outbox: deque[TransitionChunk] = deque()
        # Per stream, the last sequence number the current learner has received.
        self._sent_through: dict[str, int] = {}
        if self.spool is not None:
            # What a killed predecessor recorded and the learner had not checkpointed goes first.
            self.outbox.extend(self.spool.left_by_earlier_incarnations(self.incarnation))
        self.sequence = 0
        self.version = -1
        self.connected = True
        self.counters = {
            "steps": 0,
            "episodes": 0,
            # Transitions a learner checkpoint holds, this incarnation's and those recovered from the spool.
            "stored_transitions": 0,
            "recovered_transitions": sum(len(chunk) for chunk in self.outbox),
            "parameter_updates": 0,
            "disconnects": 0,
        }
        self.periods: list[float] = []
        #: How long each reset took (s): homing a real arm is its own motion, not a control period.
        self.reset_seconds: list[float] = []
        self.realtime_priority = realtime_priority
        self.spin_seconds = spin_seconds
        self.scheduling = "SCHED_OTHER (not requested)"
        self.keep_log = keep_log
        self.sent_log: list[TransitionChunk] = []
        # The control thread hands sealed chunks over through _sealed and takes fetched parameters from _fetched;
        # the sender thread owns the outbox and every call to the learner, so no network wait lands in a period.
        self._sealed: deque[TransitionChunk] = deque()
        self._fetched: tuple[int, dict[str, np.ndarray]] | None = None
        self._sender: threading.Thread | None = None
        self._stop_sending = threading.Event()
        # Set by the control thread at each episode end and sync period: parameters are fetched then, not on every
        # exchange (they are the whole policy).
        self._want_parameters = threading.Event()
        self._sender_error: BaseException | None = None

    # ------------------------------------------------------------------ learner traffic

    @property
    def stream(self) -> str:
        """The key the learner numbers this incarnation's chunks under."""
        return TransitionChunk(self.actor_id, 0, incarnation=self.incarnation).stream

    def _flush(self) -> None:
        """Send what the learner has not got yet, then drop (and count) what it has checkpointed."""
        try:
            for chunk in list(self.outbox):
                if chunk.sequence > self._sent_through.get(chunk.stream, 0):
                    self.link.insert(chunk)
                    self._sent_through[chunk.stream] = chunk.sequence
            confirmed = {stream: self.link.confirmed(stream) for stream in {chunk.stream for chunk in self.outbox}}
        except LearnerUnavailable:
            self._lost_learner()
            return
        kept: deque[TransitionChunk] = deque()
        for chunk in self.outbox:
            if chunk.sequence <= confirmed[chunk.stream]:
                self.counters["stored_transitions"] += len(chunk)
                if self.spool is not None:
                    self.spool.forget(chunk)
            else:
                kept.append(chunk)
        self.outbox = kept

    def _sync_parameters(self) -> None:
        try:
            version, parameters = self.link.get_parameters(self.version)
        except LearnerUnavailable:
            self._lost_learner()
            return
        if parameters is not None:
            self._load_parameters(version, parameters)

    def _load_parameters(self, version: int, parameters: dict[str, np.ndarray]) -> None:
        """Load a published policy (with the observation statistics, when the learner normalises) into the actor."""
        policy = unpack_statistics(parameters, self.normalizer)
        # A copy: the arrays Ray hands over are read-only.
        self.model.policy.load_state_dict({key: th.tensor(value) for key, value in policy.items()})
        self.version = version
        self.counters["parameter_updates"] += 1

    def _lost_learner(self) -> None:
        if self.connected:
            self.counters["disconnects"] += 1
        self.connected = False
        # Whatever the old learner had not checkpointed must go again to the new one.
        self._sent_through = {}

    def _reconnect(self) -> None:
        hold = getattr(self.env.unwrapped, "hold", None)  # the robot holds its pose while the learner is away
        if self._sender is not None:
            # The sender thread reconnects.
            while not self.connected:
                if hold is not None:
                    hold()
                self._raise_sender_error()
                time.sleep(self.retry_period)
            return
        while not self.connected:
            if hold is not None:
                hold()
            try:
                self.link.reconnect()
                self.connected = True
            except LearnerUnavailable:
                time.sleep(self.retry_period)
        self._flush()
        self._sync_parameters()

    def _seal(self, chunk: TransitionChunk) -> TransitionChunk:
        if self.keep_log:
            self.sent_log.append(chunk)
        if self._sender is not None:
            self._sealed.append(chunk)  # the sender thread sends it
        else:
            self.outbox.append(chunk)
            self._flush()
        self.sequence += 1
        return self._new_chunk()

    def _new_chunk(self) -> TransitionChunk:
        return TransitionChunk(self.actor_id, self.sequence + 1, incarnation=self.incarnation)

    # ------------------------------------------------------------------ the sender thread

    def _send_forever(self, period: float) -> None:
        """Move sealed chunks to the outbox, send them, fetch new parameters; reconnect when the learner is gone."""
        try:
            while not self._stop_sending.is_set():
                while self._sealed:
                    self.outbox.append(self._sealed.popleft())
                if not self.connected:
                    try:
                        self.link.reconnect()
                        self.connected = True
                    except LearnerUnavailable:
                        self._stop_sending.wait(self.retry_period)
                        continue
                self._flush()
                if self.connected and self._want_parameters.is_set():
                    self._want_parameters.clear()
                    try:
                        version, parameters = self.link.get_parameters(
                            self.version if self._fetched is None else self._fetched[0]
                        )
                    except LearnerUnavailable:
                        self._lost_learner()
                        continue
                    if parameters is not None:
                        self._fetched = (version, parameters)
                self._stop_sending.wait(period)
        except BaseException as error:  # surfaced in the control thread, which must not run on without a sender
            self._sender_error = error

    def _start_sender(self) -> None:
        self._stop_sending.clear()
        self._sender = threading.Thread(target=self._send_forever, args=(min(self.period, 0.05),), name="sender", daemon=True)
        self._sender.start()

    def _stop_sender(self) -> None:
        if self._sender is not None:
            self._stop_sending.set()
            self._sender.join()
            self._sender = None
        while self._sealed:
            self.outbox.append(self._sealed.popleft())
        self._raise_sender_error()

    def _raise_sender_error(self) -> None:
        if self._sender_error is not None:
            error, self._sender_error = self._sender_error, None
            raise RuntimeError(f"the actor's sender thread failed: {error}") from error

    def _load_fetched(self) -> None:
        """Load parameters the sender fetched (in the control thread: the normaliser is the policy's)."""
        fetched, self._fetched = self._fetched, None
        if fetched is not None and fetched[0] > self.version:
            self._load_parameters(*fetched)

    # ------------------------------------------------------------------ control loop

    def send_recovered(self) -> int:
        """
        Send what earlier incarnations left in the spool and wait until the learner has it (stored, not yet
        checkpointed), so that the learner's step count includes it before this incarnation steps.

        :return: Transitions recovered from the spool
        """
        if self.outbox:
            self._sent_through = {}
            while True:
                if not self.connected:
                    self._reconnect()
                self._flush()
                if self.connected:
                    break
        return self.counters["recovered_transitions"]

    def run(self, n_steps: int, seed: int | None = None, stop: Callable[[], bool] | None = None) -> dict[str, Any]:
        """
        Run ``n_steps`` env steps (finishing with a partial chunk), then wait until the learner has
        checkpointed everything.

        :param n_steps: Env steps to run
        :param seed: Seed of the first reset
        :param stop: Asked after every control step: True ends the run there (the episode cut short, as a truncation),
            and every step so far still reaches the learner's checkpoint
        :return: The counters
        """
        self._sync_parameters()
        self._start_sender()
        if self.realtime_priority:
            # The control thread only: the sender thread stays at normal priority.
            self.scheduling = request_realtime_priority()
        obs = self._timed_reset(seed=seed)
        chunk = self._new_chunk()
        last_sync = next_tick = time.monotonic()
        last_tick = None
        for _ in range(n_steps):
            if not self.connected:
                if len(chunk):
                    self._cut_short(chunk)
                    chunk = self._seal(chunk)
                self._reconnect()
                obs = self._timed_reset()
                next_tick, last_tick = time.monotonic(), None
            wait_until(next_tick, self.spin_seconds)
            now = time.monotonic()
            if last_tick is not None:
                self.periods.append(now - last_tick)
            last_tick = now
            next_tick = max(next_tick + self.period, now)

            action = exploration_action(self.model, obs if self.normalizer is None else self.normalizer.normalize_obs(obs))
            next_obs, reward, terminated, truncated, info = self.env.step(action)
            chunk.append(obs, action, next_obs, float(reward), terminated, truncated, info)
            if self.spool is not None:
                self.spool.write_last_step(chunk)
            self.counters["steps"] += 1
            obs = next_obs
            if terminated or truncated:
                self.counters["episodes"] += 1
                chunk = self._seal(chunk)
                if self.sync_each_episode:
                    self._load_fetched()
                    self._want_parameters.set()
                    last_sync = time.monotonic()
                obs = self._timed_reset()
                # The next episode's first period starts after the reset.
                next_tick, last_tick = time.monotonic(), None
            elif len(chunk) >= self.chunk_size:
                chunk = self._seal(chunk)
            if time.monotonic() - last_sync >= self.sync_period:
                self._load_fetched()
                self._want_parameters.set()
                last_sync = time.monotonic()
            self._raise_sender_error()
            if stop is not None and stop():
                break
        if len(chunk):
            self._cut_short(chunk)
            self._seal(chunk)
        self._stop_sender()
        while self.outbox:
            if not self.connected:
                self._reconnect()
            try:
                self.link.request_checkpoint()
            except LearnerUnavailable:
                self._lost_learner()
                continue
            self._flush()
            if self.outbox:
                time.sleep(self.retry_period)
        return dict(self.counters)

    def _cut_short(self, chunk: TransitionChunk) -> None:
        """End the chunk's episode at its last step, as a truncation (in the spool too)."""
        chunk.truncations[-1] = True
        if self.spool is not None:
            self.spool.write_last_step(chunk)

    def _timed_reset(self, seed: int | None = None) -> Any:
        started = time.monotonic()
        obs, _ = self.env.reset(seed=seed)
        self.reset_seconds.append(time.monotonic() - started)
        return obs

    def report(self) -> dict[str, Any]:
        """
        :return: Counters, the parameter version, and every recorded transition's observation and action with its
            intervention flag (for tests and monitoring)
        """
        transitions = [
            (obs, action, intervened)
            for chunk in self.sent_log
            for obs, action, intervened in zip(chunk.observations, chunk.actions, chunk.intervened, strict=True)
        ]
        return {
            "counters": dict(self.counters),
            "version": self.version,
            "policy_parameters": {k: v.detach().cpu().numpy() for k, v in self.model.policy.state_dict().items()},
            "observations": [t[0] for t in transitions],
            "actions": np.array([t[1] for t in transitions]),
            INTERVENED: np.array([t[2] for t in transitions], dtype=bool),
            "periods": list(self.periods),
            "reset_seconds": list(self.reset_seconds),
            "scheduling": self.scheduling,
            "observation_statistics": {
                key: value for key, value in pack_statistics(self.normalizer).items() if key.endswith(("mean", "count"))
            },
        }
