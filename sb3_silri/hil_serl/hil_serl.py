"""HIL-SERL (Luo et al., 2024): SAC with RLPD's symmetric sampling, LayerNorm critics and a critic-to-actor
ratio, learning from the same online buffer D_R and intervention buffer D_I as SiLRI."""

from collections import defaultdict
from typing import Any, ClassVar

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.sac import SAC

from sb3_silri.common.buffers import Samples
from sb3_silri.common.interventions import (
    InterventionMixin,
)
from sb3_silri.common.updates import Statistic, append_statistics, counts_learner_time, frozen, polyak_update
from sb3_silri.common.validation import validate_counts, validate_discount, validate_max_grad_norm
from sb3_silri.hil_serl.policies import CnnPolicy, HILSERLPolicy, MlpPolicy, MultiInputPolicy


def soft_td_loss(
    current_q_values: tuple[th.Tensor, ...],
    next_q_values: tuple[th.Tensor, ...],
    next_log_prob: th.Tensor,
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
    ent_coef: th.Tensor | float,
) -> th.Tensor:
    """
    SAC's soft TD loss of the critic ensemble:
    ``Σ_k mean[(r + γ(1 − d)·(min_j Q̂_j(s', a') − α·log π(a'|s')) − Q_k(s, a))²]`` with ``a' ~ π(·|s')``.

    :param current_q_values: Q_k(s, a) of each online critic, each of shape (batch, 1)
    :param next_q_values: Q̂_j(s', a') of each target critic, each of shape (batch, 1)
    :param next_log_prob: log π(a'|s'), shape (batch, 1)
    :param rewards: Rewards, shape (batch, 1)
    :param dones: Termination flags (time-limit truncations already masked out), shape (batch, 1)
    :param discounts: γ, or per-sample discounts of shape (batch, 1)
    :param ent_coef: The entropy temperature α
    :return: The scalar loss
    """
    with th.no_grad():
        next_q = th.min(th.cat(next_q_values, dim=1), dim=1, keepdim=True).values - ent_coef * next_log_prob
        target = rewards + (1.0 - dones) * discounts * next_q
    losses = [F.mse_loss(current_q, target) for current_q in current_q_values]
    return sum(losses[1:], losses[0])


#: How the actor's objective combines the critics: "min" (the SiLRI authors' SAC, and SB3's) or "mean"
#: (RLPD's ensemble mean, as the serl / HIL-SERL code computes it).
CRITIC_REDUCTIONS = ("min", "mean")


def soft_actor_loss(
    q_values: tuple[th.Tensor, ...], log_prob: th.Tensor, ent_coef: th.Tensor | float, critic_reduction: str = "min"
) -> th.Tensor:
    """
    SAC's actor loss: ``mean_s[α·log π(a|s) − min_k Q_k(s, a)]`` (or ``mean_k`` with ``critic_reduction="mean"``,
    RLPD's), ``a ~ π(·|s)`` reparameterised. No imitation term: HIL-SERL uses the human's data only as
    off-policy experience.

    :param q_values: Q_k(s, a) of each online critic, each of shape (batch, 1)
    :param log_prob: log π(a|s), shape (batch, 1)
    :param ent_coef: The entropy temperature α (held fixed here)
    :param critic_reduction: One of :data:`CRITIC_REDUCTIONS`
    :return: The scalar loss
    """
    stacked = th.cat(q_values, dim=1)
    if critic_reduction == "min":
        q_value = stacked.min(dim=1, keepdim=True).values
    elif critic_reduction == "mean":
        q_value = stacked.mean(dim=1, keepdim=True)
    else:
        raise ValueError(f"critic_reduction must be one of {CRITIC_REDUCTIONS}, got {critic_reduction!r}")
    return (ent_coef * log_prob - q_value).mean()


def temperature_loss(log_ent_coef: th.Tensor, log_prob: th.Tensor, target_entropy: float) -> th.Tensor:
    """
    SAC's automatic temperature: ``−mean[log α · (log π(a|s) + H̄)]`` raises α while the policy's entropy is
    below the target H̄ and lowers it above.

    :param log_ent_coef: log α (the trained parameter)
    :param log_prob: log π(a|s), shape (batch, 1)
    :param target_entropy: H̄ (HIL-SERL: −(action dims)/2)
    :return: The scalar loss
    """
    return -(log_ent_coef * (log_prob + target_entropy).detach()).mean()


class HILSERL(InterventionMixin, SAC):
    """
    HIL-SERL, the SiLRI paper's main baseline: SAC whose every batch is half online data (D_R) and half
    demonstrations + interventions (D_I), RLPD-style, with LayerNorm twin critics, ``critic_updates_per_step``
    critic steps per actor step, target entropy −(action dims)/2 and γ 0.97. The human's data enter only as
    experience, never as an imitation target. A discrete gripper is learned as one more continuous SAC
    dimension (HIL-SERL trains a separate DQN grasp critic for it; not reproduced here).

    Paper: Luo et al., 2024, https://arxiv.org/abs/2410.21845 (HIL-SERL); RLPD: Ball et al., 2023,
    https://arxiv.org/abs/2302.02948

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: Learning rate of actor, critics and temperature
    :param buffer_size: Capacity of the online buffer D_R
    :param learning_starts: How many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size drawn from D_R for each critic step (RLPD: half of 256)
    :param tau: Polyak coefficient of the target critics
    :param gamma: Discount factor
    :param train_freq: Update the model every ``train_freq`` steps
    :param gradient_steps: Learner steps (one actor step each) per rollout; -1 means as many as env steps
    :param action_noise: Extra exploration noise on top of SAC's sampling (none by default)
    :param replay_buffer_class: Class of D_R; D_I is always a plain buffer
    :param replay_buffer_kwargs: Keyword arguments of D_R
    :param optimize_memory_usage: Memory-efficient variant of D_R (never used for D_I)
    :param n_steps: n-step returns for D_R
    :param ent_coef: Entropy temperature α, or "auto" / "auto_<initial value>" to learn it
    :param target_entropy: H̄; "auto" means −(action dims)/2 as in HIL-SERL
    :param critic_updates_per_step: Critic steps per actor (and temperature) step
    :param actor_critic_reduction: How the actor's objective combines the critics, one of
        :data:`CRITIC_REDUCTIONS`: ``"min"`` as the SiLRI authors ran HIL-SERL, ``"mean"`` as RLPD / serl do
    :param max_grad_norm: Global gradient-norm bound of every optimizer step (critic, actor, temperature);
        None does not clip (the SiLRI authors clip at 40)
    :param intervention_buffer_size: Capacity of the intervention buffer D_I
    :param intervention_batch_size: Minibatch size drawn from D_I for each critic step
    :param demonstrations: Id of a local Minari dataset whose episodes fill D_I when the model is created
    :param intervention_info_keys: The (flag, executed action) info keys of a person's takeover; None reads both
        known conventions, ours / HIL-SERL's (``intervened``, ``intervene_action``) and LeRobot's / gym-hil's
        (``is_intervention``, ``teleop_action``)
    :param expect_interventions: Whether the env has a copilot that takes over: a warning is given once if no takeover
        arrives within the first 1,000 env steps (keys unknown to the model are named whether or not this is set)
    :param image_augmentation_pad: DrQ's random shift of the learner batch's camera images by up to this many pixels
        (observations and next observations, for critic and actor); 0 switches it off, and state-only observations
        refuse any other value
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
    policy: HILSERLPolicy

    def __init__(
        self,
        policy: str | type[HILSERLPolicy],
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
        ent_coef: str | float = "auto_0.01",
        target_entropy: str | float = "auto",
        critic_updates_per_step: int = 2,
        actor_critic_reduction: str = "min",
        max_grad_norm: float | None = 40.0,
        intervention_buffer_size: int = 200_000,
        intervention_batch_size: int = 128,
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
        validate_counts(critic_updates_per_step=critic_updates_per_step, intervention_batch_size=intervention_batch_size)
        if actor_critic_reduction not in CRITIC_REDUCTIONS:
            raise ValueError(f"actor_critic_reduction must be one of {CRITIC_REDUCTIONS}, got {actor_critic_reduction!r}")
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
            ent_coef=ent_coef,
            target_entropy=target_entropy,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.critic_updates_per_step = critic_updates_per_step
        self.actor_critic_reduction = actor_critic_reduction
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

    def _setup_model(self) -> None:
        if self.target_entropy == "auto":
            assert isinstance(self.action_space, spaces.Box)
            self.target_entropy = -float(np.prod(self.action_space.shape)) / 2.0
        self._choose_replay_buffer_class()
        super()._setup_model()
        self._setup_intervention_buffer()
        self._setup_scaling()

    def _temperature(self) -> th.Tensor:
        if self.log_ent_coef is not None:
            return th.exp(self.log_ent_coef.detach())
        return self.ent_coef_tensor

    def _critic_step(self, data: Samples) -> Statistic:
        discounts = data.discounts if data.discounts is not None else self.gamma
        with th.no_grad():
            next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
            next_q_values = self.scaling.target_subset(self.critic_target(data.next_observations, next_actions))
        loss = soft_td_loss(
            self.critic(data.observations, data.actions),
            next_q_values,
            next_log_prob.reshape(-1, 1),
            data.rewards,
            data.dones,
            discounts,
            self._temperature(),
        )
        self._optimize(loss, self.critic.optimizer)
        self.n_critic_updates += 1
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        return loss.detach()

    def _actor_step(self, obs: Any) -> dict[str, Statistic]:
        actions, log_prob = self.actor.action_log_prob(obs)
        log_prob = log_prob.reshape(-1, 1)
        stats: dict[str, Statistic] = {}
        if self.log_ent_coef is not None and self.ent_coef_optimizer is not None:
            assert isinstance(self.target_entropy, float)
            loss = temperature_loss(self.log_ent_coef, log_prob, self.target_entropy)
            self._optimize(loss, self.ent_coef_optimizer)
            stats["ent_coef_loss"] = loss.detach()
        ent_coef = self._temperature()
        with frozen(self.critic, keep=self.actor):
            q_values = self.critic(obs, actions)
        loss = soft_actor_loss(q_values, log_prob, ent_coef, self.actor_critic_reduction)
        self._optimize(loss, self.actor.optimizer)
        self.n_actor_updates += 1
        stats.update(actor_loss=loss.detach(), ent_coef=ent_coef.detach(), q_mean=th.cat(q_values, 1).detach().mean())
        return stats

    @counts_learner_time
    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        if not self._has_learning_data():
            return
        stats: dict[str, list[Statistic]] = defaultdict(list)
        for data in self._learner_steps(gradient_steps, self.critic_updates_per_step, batch_size, stats):
            append_statistics(stats, self._actor_step(data.observations))
        self._record_train_stats(stats)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "intervention_replay", "last_grad_norms", "scaling"]
