"""HG-DAgger (human-gated DAgger): behavior cloning on the demonstrations and the human's takeovers only."""

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_silri.common.intervention_td3 import InterventionTD3
from sb3_silri.common.losses import behavior_cloning_loss
from sb3_silri.common.updates import counts_learner_time, statistic_means
from sb3_silri.hg_dagger.policies import CnnPolicy, HGDAggerPolicy, MlpPolicy, MultiInputPolicy


class HGDAgger(InterventionTD3):
    """
    HG-DAgger with the shared actor, buffers, info contract and hyperparameters: every learner step fits the actor
    (and the gripper head, if any) to the human's actions in D_I (demonstrations and intervention segments) and
    nothing else. It builds no critic, β or λ. The robot's own transitions still go to D_R, unused for learning,
    so that runs compare like for like.

    Paper: Kelly et al., 2019, https://arxiv.org/abs/1810.02890

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from
    :param learning_rate: Learning rate of the actor and critics (a schedule is accepted)
    :param buffer_size: Capacity of the online buffer D_R
    :param learning_starts: How many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size drawn from D_R (unused: HG-DAgger learns from D_I alone)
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
    :param exploration_noise_std: Std of the Gaussian exploration noise (normalised units) when ``action_noise`` is
        None; 0 (none) by default: HG-DAgger runs the policy it cloned
    :param intervention_buffer_size: Capacity of the intervention buffer D_I
    :param intervention_batch_size: The behavior-cloning minibatch drawn from D_I for each update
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
    policy: HGDAggerPolicy

    def __init__(
        self,
        policy: str | type[BasePolicy],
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
        exploration_noise_std: float = 0.0,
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
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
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
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            exploration_noise_std=exploration_noise_std,
            intervention_buffer_size=intervention_buffer_size,
            intervention_batch_size=intervention_batch_size,
            critic_updates_per_step=critic_updates_per_step,
            target_update=target_update,
            max_grad_norm=max_grad_norm,
            demonstrations=demonstrations,
            intervention_info_keys=intervention_info_keys,
            expect_interventions=expect_interventions,
            image_augmentation_pad=image_augmentation_pad,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            scaling_kwargs=None,  # no critic: the target subset, resets and decay have nothing to act on
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def _setup_model(self) -> None:
        # D_R and the policy, without TD3's aliases of the critics and targets that this policy does not build.
        self._choose_replay_buffer_class()
        OffPolicyAlgorithm._setup_model(self)
        self._create_aliases()
        self._setup_human_side()
        self._setup_scaling()

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.gripper = self.policy.gripper

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "actor.optimizer"]
        if self.gripper is not None:
            state_dicts.append("gripper.optimizer")
        return state_dicts, []

    @counts_learner_time
    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        if self.intervention_buffer.size() == 0:
            return
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer])
        n_continuous = self.policy.n_continuous_actions
        losses, gripper_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self._augmented(self.intervention_buffer.sample(self.intervention_batch_size, env=self._vec_normalize_env))
            loss = behavior_cloning_loss(self.actor(data.observations)[:, :n_continuous], data.actions[:, :n_continuous])
            self._optimize(loss, self.actor.optimizer)
            self.n_actor_updates += 1
            losses.append(loss.detach())
            if self.gripper is not None:
                gripper_losses.append(self._gripper_step(data))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, value in statistic_means({"bc_loss": losses, "gripper_loss": gripper_losses}).items():
            self.logger.record(f"train/{key}", value)
        self.logger.record("train/intervention_buffer_size", self.intervention_buffer.size())
