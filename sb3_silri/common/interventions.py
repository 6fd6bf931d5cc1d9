"""The human-in-the-loop side of every algorithm of this package (SiLRI, HG-DAgger, HIL-SERL, ConRFT).

The mixin goes before the SB3 algorithm in the bases (``class SiLRI(InterventionMixin, TD3)``). It owns D_I's writer
(:class:`sb3_silri.common.intervention_replay.InterventionReplayBuffer`), to which SB3's ``_store_transition`` hands
every step, and draws the symmetric D_R + D_I learner batch. Its pieces are mixins of one job each: demonstrations
(:mod:`~sb3_silri.common.demonstration_import`), checkpoints (:mod:`~sb3_silri.common.checkpoints`), the model's
files (:mod:`~sb3_silri.common.model_files`) and the learner steps (:mod:`~sb3_silri.common.learner_steps`).
"""

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_silri.common.buffers import (
    Samples,
    make_intervention_buffer,
)
from sb3_silri.common.checkpoints import CheckpointMixin
from sb3_silri.common.demonstration_import import DemonstrationMixin
from sb3_silri.common.intervention_replay import InterventionReplayBuffer, validate_info_keys
from sb3_silri.common.learner_steps import LearnerStepsMixin
from sb3_silri.common.model_files import ModelFilesMixin
from sb3_silri.common.validation import check_finite_step
from sb3_silri.common.vision import augment_observations
from silri_envs.backbones import image_keys
from silri_envs.info_keys import INTERVENE_ACTION, INTERVENED

SelfInterventionMixin = TypeVar("SelfInterventionMixin", bound="InterventionMixin")


def _one_row(observation: Any) -> Any:
    """:return: One observation as a batch of one (each key of a dict)"""
    if isinstance(observation, dict):
        return {key: np.asarray(value)[None] for key, value in observation.items()}
    return np.asarray(observation)[None]


class InterventionMixin(DemonstrationMixin, CheckpointMixin, ModelFilesMixin, LearnerStepsMixin):
    """
    D_I and everything that fills or samples it. The host class is an SB3 off-policy algorithm that sets
    ``intervention_buffer_size`` and ``intervention_batch_size`` before ``_setup_model``.
    """

    # What the host algorithm (SB3's TD3 or SAC) provides, declared here for the type checker.
    action_space: spaces.Box
    observation_space: spaces.Space
    device: th.device
    policy: Any
    num_timesteps: int
    replay_buffer: ReplayBuffer | None
    _vec_normalize_env: Any
    logger: Any
    _n_updates: int
    gamma: float
    verbose: int

    #: D_R and D_I behind their one writer (built at setup, kept out of the zip).
    intervention_replay: InterventionReplayBuffer
    intervention_buffer_size: int
    intervention_batch_size: int
    demonstrations: str | None = None
    n_demonstration_transitions: int = 0
    #: Global gradient-norm bound applied to every optimizer step (None: no clipping).
    max_grad_norm: float | None = None
    #: Whether the model trained on VecNormalize's observations (saved with it: ``sb3_silri.export`` checks it).
    normalized_observations: bool = False
    #: The (flag, executed action) info keys of a takeover; None reads every known convention.
    intervention_info_keys: tuple[str, str] | None = None
    #: Whether the env is expected to report takeovers (a copilot is attached): silence is then said once.
    expect_interventions: bool = False
    #: DrQ's random shift of the learner batch's camera images, in pixels (0: off).
    image_augmentation_pad: int = 0
    _image_keys: list[str] = []  # noqa: RUF012  (replaced at setup)
    #: The means of the last learner step's statistics (losses, λ, slack, ...), as logged under ``train/``.
    last_train_stats: dict[str, float] = {}  # noqa: RUF012  (replaced, never mutated)

    def _set_human_side(
        self,
        intervention_buffer_size: int,
        intervention_batch_size: int,
        max_grad_norm: float | None,
        demonstrations: str | None,
        intervention_info_keys: tuple[str, str] | None,
        expect_interventions: bool,
        image_augmentation_pad: int,
    ) -> None:
        """
        Keep the host's human-in-the-loop settings (each algorithm's constructor documents them) and zero the counters;
        called by every host's ``__init__`` after SB3's and before :meth:`_finish_init`.
        """
        self.intervention_buffer_size = intervention_buffer_size
        self.intervention_batch_size = intervention_batch_size
        self.max_grad_norm = max_grad_norm
        self.demonstrations = demonstrations
        self.intervention_info_keys = validate_info_keys(intervention_info_keys)
        self.expect_interventions = expect_interventions
        self.image_augmentation_pad = image_augmentation_pad
        self.n_intervened_transitions = 0
        self.n_demonstration_transitions = 0

    def _finish_init(self, init_setup_model: bool) -> None:
        """Build the model, as SB3's constructors do, and fill D_I with the demonstrations named at construction."""
        if init_setup_model:
            self._setup_model()  # type: ignore[attr-defined]
            if self.demonstrations is not None:
                self.add_minari_dataset(self.demonstrations)

    def _choose_replay_buffer_class(self) -> None:
        """
        An observation space with camera keys gets the frame-once D_R (and through it the frame-sharing D_I) unless the
        user named a class, as SB3 picks its ``DictReplayBuffer`` by itself: SB3's buffer holds each frame twice.
        """
        from sb3_silri.common.frame_buffer import FrameOnceDictReplayBuffer

        dict_images = isinstance(self.observation_space, spaces.Dict) and image_keys(self.observation_space)
        if self.replay_buffer_class is None and dict_images and not self.optimize_memory_usage:
            self.replay_buffer_class = FrameOnceDictReplayBuffer

    def _setup_intervention_buffer(self) -> None:
        assert isinstance(self.action_space, spaces.Box)
        if len(self.action_space.shape) != 1:
            # A takeover's action is checked against this shape; a 2-D Box would fail at the first one, blaming it.
            raise ValueError(
                f"the action space must be a 1-D Box (one vector of commands), got shape {self.action_space.shape}: "
                "flatten it with a gymnasium ActionWrapper before building the model"
            )
        self._image_keys = image_keys(self.observation_space)
        if self.image_augmentation_pad < 0:
            pad = self.image_augmentation_pad
            raise ValueError(f"image_augmentation_pad must be >= 0 pixels (0 switches it off), got {pad}")
        if self.image_augmentation_pad > 0 and not self._image_keys:
            raise ValueError("image_augmentation_pad shifts camera images, and these observations have none: leave it at 0")
        assert self.replay_buffer is not None
        intervened_so_far = self._pending_intervened_transitions()
        self.intervention_replay = InterventionReplayBuffer(
            self.replay_buffer,
            make_intervention_buffer(
                self.intervention_buffer_size, self.observation_space, self.action_space, self.device, self.replay_buffer
            ),
            self.gamma,
            info_keys=self.intervention_info_keys,
            expect_interventions=self.expect_interventions,
            row_extras=self._intervention_row_extras(),
        )
        self.intervention_replay.n_intervened_transitions = intervened_so_far

    def _intervention_row_extras(self) -> dict[str, float]:
        """:return: The per-row columns of D_I this algorithm keeps, name → the value of an online takeover's row"""
        return {}

    def _pending_intervened_transitions(self) -> int:
        """The count set before D_I's writer existed: by ``__init__``, or read from a zip by SB3's ``load``."""
        # SB3's load writes the zip's value into __dict__.
        return int(self.__dict__.pop("n_intervened_transitions", 0))

    @property
    def intervention_buffer(self) -> ReplayBuffer:
        """D_I, the intervention buffer: demonstrations and online takeovers."""
        return self.intervention_replay.interventions

    @property
    def n_intervened_transitions(self) -> int:
        """Online transitions a person executed, over the model's life (each is a row written to D_I)."""
        if "intervention_replay" not in self.__dict__:
            return int(self.__dict__.get("n_intervened_transitions", 0))
        return self.intervention_replay.n_intervened_transitions

    @n_intervened_transitions.setter
    def n_intervened_transitions(self, value: int) -> None:
        if "intervention_replay" not in self.__dict__:
            self.__dict__["n_intervened_transitions"] = int(value)
        else:
            self.intervention_replay.n_intervened_transitions = int(value)

    def add_transitions(
        self,
        observations: Sequence[Any],
        next_observations: Sequence[Any],
        actions: np.ndarray,
        rewards: Sequence[float],
        terminations: Sequence[bool],
        truncations: Sequence[bool],
        intervened: Sequence[bool],
    ) -> None:
        """
        Store steps an actor took elsewhere (the actor–learner split) as ``learn()`` stores its own: D_R, and D_I for
        each takeover, through the one writer (:attr:`intervention_replay`); the step counter; VecNormalize's
        observation statistics.

        :param observations: Each step's observation, unbatched (a dict of arrays for a Dict space)
        :param next_observations: Each step's next observation (the terminal one where the episode ended)
        :param actions: The executed actions in env units (the person's where they took over), shape (steps, n)
        :param rewards: Each step's reward
        :param terminations: Whether each step ended the episode by termination
        :param truncations: Whether each step ended it by the time limit
        :param intervened: Whether each step's action was the person's
        """
        actions = np.asarray(actions)
        scaled = self.policy.scale_action(actions)
        for step in range(len(rewards)):
            obs, next_obs = _one_row(observations[step]), _one_row(next_observations[step])
            done = np.array([terminations[step] or truncations[step]])
            info: dict[str, Any] = {"TimeLimit.truncated": truncations[step] and not terminations[step]}
            if intervened[step]:
                # The info contract as the actor's env reported it: the executed action was the person's.
                info.update({INTERVENED: True, INTERVENE_ACTION: actions[step]})
            self.intervention_replay.add(obs, next_obs, scaled[step : step + 1], np.array([rewards[step]]), done, [info])
            self.num_timesteps += 1
        normalizer = self.get_vec_normalize_env()
        if normalizer is not None and normalizer.norm_obs:
            # What VecNormalize does at each env step, for the steps the actor took.
            if isinstance(normalizer.obs_rms, dict):
                for key, stats in normalizer.obs_rms.items():
                    stats.update(np.stack([obs[key] for obs in observations]))
            else:
                normalizer.obs_rms.update(np.stack(observations))

    def learn(
        self: SelfInterventionMixin,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfInterventionMixin:
        """
        SB3's ``learn``; the run's TensorBoard folder is named after the algorithm (``SiLRI_1``, ``HILSERL_1``, ...).

        :param total_timesteps: Env steps to train for
        :param callback: Callback(s) called at every step
        :param log_interval: Episodes between two logs
        :param tb_log_name: Name of the run for TensorBoard; None is the algorithm's class name
        :param reset_num_timesteps: Whether to reset the step counter (False continues a run)
        :param progress_bar: Whether to show a progress bar
        :return: The trained model
        """
        return super().learn(  # type: ignore[misc]
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=type(self).__name__ if tb_log_name is None else tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    # ------------------------------------------------------------------ online transitions

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        check_finite_step(new_obs, reward, self.num_timesteps)
        for done, info in zip(dones, infos, strict=True):
            # At an episode's end new_obs is already the next episode's first observation: the episode's last one,
            # which SB3 stores as this step's next observation, is in the info.
            if done and info.get("terminal_observation") is not None:
                check_finite_step(info["terminal_observation"], reward, self.num_timesteps, "final ")
        # SB3 restores terminal observations and undoes VecNormalize, then hands the step to D_I's writer, which
        # stores it in D_R (the human's action where he took over) and the takeovers in D_I.
        super()._store_transition(self.intervention_replay, buffer_action, new_obs, reward, dones, infos)  # type: ignore[misc]

    # ------------------------------------------------------------------ sampling

    def _sample_learner_batch(self, batch_size: int) -> Samples:
        """
        The symmetric batch of :meth:`InterventionReplayBuffer.sample`, its camera images shifted when asked.

        :param batch_size: How many transitions to draw from D_R
        :return: The concatenated samples
        """
        batch = self.intervention_replay.sample(batch_size, self.intervention_batch_size, env=self._vec_normalize_env)
        return self._augmented(batch)

    def _augmented(self, batch: Any) -> Any:
        """
        :param batch: Samples of D_R and/or D_I
        :return: Them with DrQ's random shift of the camera images when ``image_augmentation_pad`` > 0: observations
            and next observations shifted independently (the critic, the actor and HG-DAgger's cloning all see them)
        """
        if self.image_augmentation_pad <= 0:
            return batch
        pad = self.image_augmentation_pad
        return batch._replace(
            observations=augment_observations(batch.observations, self._image_keys, pad),
            next_observations=augment_observations(batch.next_observations, self._image_keys, pad),
        )
