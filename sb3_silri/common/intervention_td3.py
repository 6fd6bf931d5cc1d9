"""The TD3-style base of SiLRI, ConRFT and HG-DAgger: D_R and D_I, the twin-critic TD step with its target updates,
the exploration noise and the discrete gripper head. Each algorithm adds only what it trains (SiLRI β and λ, ConRFT
Cal-QL, HG-DAgger drops the critics), as SB3's DDPG is TD3 with settings and sb3-contrib's TQC sits beside SAC."""

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.td3 import TD3

from sb3_silri.common.buffers import Samples
from sb3_silri.common.interventions import (
    InterventionMixin,
)
from sb3_silri.common.losses import gripper_bc_loss, td_loss
from sb3_silri.common.policies import CnnPolicy, GripperNetwork, InterventionTD3Policy, MlpPolicy, MultiInputPolicy
from sb3_silri.common.updates import Statistic, polyak_update
from sb3_silri.common.validation import validate_counts, validate_discount, validate_max_grad_norm

#: When the target actor and critics are Polyak-averaged: once per learner step, after critic, actor and λ, as the
#: paper's Algorithm 1 orders it ("learner_step"), or after every critic step, as the released code does ("critic_step").
TARGET_UPDATES = ("learner_step", "critic_step")


class InterventionTD3(InterventionMixin, TD3):
    """
    TD3 with a human in the loop: every transition goes to D_R, the human's (demonstrations and takeovers) to D_I as
    well, and each critic step learns from a D_R + D_I batch; a discrete gripper, if any, is a head of its own trained
    by behavior cloning on D_I. The actor's loss is each subclass's.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy, or a subclass of the policy class)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: Learning rate of the actor and critics (a schedule is accepted)
    :param buffer_size: Capacity of the online buffer D_R
    :param learning_starts: How many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size drawn from D_R for each update
    :param tau: Polyak coefficient of the target actor and critics
    :param gamma: Discount factor
    :param train_freq: Update the model every ``train_freq`` steps
    :param gradient_steps: Learner steps per rollout (-1: as many as env steps)
    :param action_noise: Exploration noise; None uses Gaussian noise of std ``exploration_noise_std``
    :param replay_buffer_class: Replay buffer class of D_R (None selects one for the observation space)
    :param replay_buffer_kwargs: Keyword arguments of the replay buffer
    :param optimize_memory_usage: Memory-efficient variant of D_R (never used for D_I)
    :param n_steps: n-step returns for D_R (Box observations only)
    :param target_policy_noise: Std of the Gaussian noise added to the target actor's action in the TD target
    :param target_noise_clip: Clip of that noise; None leaves it unclipped, as the public code does
    :param exploration_noise_std: Std of the Gaussian exploration noise (normalised units) when
        ``action_noise`` is None; the discrete gripper dimension gets none
    :param intervention_buffer_size: Capacity of the intervention buffer D_I
    :param intervention_batch_size: Minibatch size drawn from D_I for each update
    :param critic_updates_per_step: Critic steps per learner step (the extra ones are critic-only); the SiLRI paper
        does not say, its authors' released code runs 2 (``utd_ratio``) for SiLRI and HIL-SERL alike
    :param target_update: When the targets are Polyak-averaged, one of :data:`TARGET_UPDATES`
    :param max_grad_norm: Global gradient-norm bound of every optimizer step; None does not clip
    :param demonstrations: Id of a local Minari dataset whose episodes fill D_I when the model is created
        (not again on ``load``: D_I has its own save/load)
    :param intervention_info_keys: The (flag, executed action) info keys of a person's takeover; None reads both
        known conventions, ours / HIL-SERL's (``intervened``, ``intervene_action``) and LeRobot's / gym-hil's
        (``is_intervention``, ``teleop_action``)
    :param expect_interventions: Whether the env has a copilot that takes over: a warning is given once if no takeover
        arrives within the first 1,000 env steps (keys unknown to the model are named whether or not this is set)
    :param image_augmentation_pad: DrQ's random shift of the learner batch's camera images by up to this many pixels
        (observations and next observations); 0 switches it off, and state-only observations refuse any other value
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: The log location for TensorBoard (if None, no logging)
    :param scaling_kwargs: What lets more learner steps per env step help (:mod:`sb3_silri.common.scaling`):
        ``target_critics`` (REDQ's random subset for the TD target's minimum, with ``policy_kwargs=dict(n_critics=N)``),
        ``reset_interval`` and ``reset_catch_up`` (resets of the actor and critics, trained back on D_R ∪ D_I before the
        robot runs them), ``weight_decay`` (AdamW's decoupled decay of the actor and critics), ``seed``; None: none
        of them
    :param policy_kwargs: Additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 no output, 1 info, 2 debug
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: InterventionTD3Policy
    gripper: GripperNetwork | None

    def __init__(
        self,
        policy: str | type[InterventionTD3Policy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.97,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_policy_noise: float = 0.05,
        target_noise_clip: float | None = None,
        exploration_noise_std: float = 0.05,
        intervention_buffer_size: int = 200_000,
        intervention_batch_size: int = 128,
        critic_updates_per_step: int = 2,
        target_update: str = "critic_step",
        max_grad_norm: float | None = 40.0,
        demonstrations: str | None = None,
        intervention_info_keys: tuple[str, str] | None = None,
        expect_interventions: bool = False,
        image_augmentation_pad: int = 0,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        scaling_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        validate_counts(intervention_batch_size=intervention_batch_size, critic_updates_per_step=critic_updates_per_step)
        if target_update not in TARGET_UPDATES:
            raise ValueError(f"target_update must be one of {TARGET_UPDATES}, got {target_update!r}")
        validate_max_grad_norm(max_grad_norm)
        validate_discount(gamma)
        self.scaling_kwargs = scaling_kwargs
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_delay=1,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,  # type: ignore[arg-type]
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.exploration_noise_std = exploration_noise_std
        self.critic_updates_per_step = critic_updates_per_step
        self.target_update = target_update
        self._set_human_side(
            intervention_buffer_size,
            intervention_batch_size,
            max_grad_norm,
            demonstrations,
            intervention_info_keys,
            expect_interventions,
            image_augmentation_pad,
        )
        self._finish_init(_init_setup_model)

    # ------------------------------------------------------------------ setup

    def _setup_model(self) -> None:
        self._choose_replay_buffer_class()
        super()._setup_model()
        self._setup_human_side()
        self._setup_scaling()

    def _setup_human_side(self) -> None:
        """D_I and, unless ``action_noise`` was given, Gaussian exploration noise off the discrete gripper."""
        assert isinstance(self.action_space, spaces.Box)
        self._setup_intervention_buffer()
        if self.action_noise is None and self.exploration_noise_std > 0:
            sigma = np.full(self.action_space.shape, self.exploration_noise_std, dtype=np.float32)
            if self.policy.discrete_gripper:
                sigma[-1] = 0.0
            self.action_noise = NormalActionNoise(np.zeros_like(sigma), sigma)

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.gripper = self.policy.gripper

    # ------------------------------------------------------------------ learning

    def _gripper_step(self, data: Samples) -> Statistic:
        """
        One cross-entropy step of the discrete gripper head on a D_I batch.

        :param data: Samples of D_I
        :return: The loss
        """
        assert self.gripper is not None
        loss = gripper_bc_loss(self.gripper(data.observations), self.gripper.command_index(data.actions[:, -1]))
        self._optimize(loss, self.gripper.optimizer)
        return loss.detach()

    def _critic_td_loss(self, data: Samples) -> tuple[th.Tensor, tuple[th.Tensor, ...]]:
        """
        :param data: A learner batch
        :return: The TD loss of Eq. (9), and the online critics' Q(s, a) it was computed from
        """
        discounts = data.discounts if data.discounts is not None else self.gamma
        with th.no_grad():
            noise = th.randn_like(data.actions) * self.target_policy_noise
            if self.target_noise_clip is not None:
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            next_actions = self.policy.with_gripper_command(
                self.actor_target(data.next_observations) + noise, data.next_observations
            )
            next_q_values = self.scaling.target_subset(self.critic_target(data.next_observations, next_actions))
        current_q_values = self.critic(data.observations, data.actions)
        return td_loss(current_q_values, next_q_values, data.rewards, data.dones, discounts), current_q_values

    def _critic_step(self, data: Samples) -> Statistic:
        loss, _ = self._critic_td_loss(data)
        self._optimize(loss, self.critic.optimizer)
        self.n_critic_updates += 1
        if self.target_update == "critic_step":
            self._update_targets()
        return loss.detach()

    def _update_targets(self) -> None:
        """Polyak-average the target critic and actor (and copy their batch-norm statistics, if any)."""
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
        polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)

    # ------------------------------------------------------------------ saving

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "gripper", "intervention_replay", "last_grad_norms", "scaling"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        if self.gripper is not None:
            state_dicts = [*state_dicts, "gripper.optimizer"]
        return state_dicts, variables
