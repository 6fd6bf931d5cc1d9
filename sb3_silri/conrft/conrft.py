"""ConRFT (Chen et al., 2025), state-based and without the VLA: offline Cal-QL + behavior cloning on the
demonstrations, then online TD learning with a BC + Q actor over the mixed D_R + D_I batch."""

from collections import defaultdict
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_silri.common.buffers import Samples
from sb3_silri.common.intervention_td3 import InterventionTD3
from sb3_silri.common.losses import squared_action_distance
from sb3_silri.common.updates import Statistic, append_statistics, counts_learner_time, frozen, statistic_means
from sb3_silri.conrft.policies import CnnPolicy, MlpPolicy, MultiInputPolicy
from silri_envs.demonstrations import Episode

#: The name of D_I's per-row column that holds Cal-QL's Monte-Carlo return.
MC_RETURN = "mc_return"


def monte_carlo_returns(rewards: np.ndarray, terminations: np.ndarray, gamma: float) -> np.ndarray:
    """
    Discounted return-to-go of every step of one episode, ``G_t = r_t + γ(1 − d_t)·G_{t+1}``, ``G_T = 0``:
    Cal-QL's lower bound on the value of the data-collecting policy (a truncated episode's tail counts as 0).

    :param rewards: T rewards
    :param terminations: T termination flags
    :param gamma: Discount factor
    :return: T returns
    """
    returns = np.zeros(len(rewards), dtype=np.float32)
    running = 0.0
    for step in reversed(range(len(rewards))):
        running = float(rewards[step]) + gamma * (1.0 - float(terminations[step])) * running
        returns[step] = running
    return returns


def calibrated_cql_penalty(
    q_data: th.Tensor, q_random: th.Tensor, q_policy: th.Tensor, mc_returns: th.Tensor, alpha: float
) -> th.Tensor:
    """
    Cal-QL's conservative penalty for one critic (Nakamoto et al., 2023):
    ``α·mean_s[logsumexp_j Q(s, a_j) − Q(s, a_data)]`` over uniformly random and policy actions a_j, where the
    policy actions' values are first raised to the Monte-Carlo return, ``max(Q(s, π(s)), G(s))``, so that
    Q is pushed down only as far as the data's own returns (that calibration is what makes online
    fine-tuning start without the dip of plain CQL).

    :param q_data: Q(s, a) of the dataset actions, shape (batch, 1)
    :param q_random: Q(s, a) of uniformly random actions, shape (batch, n)
    :param q_policy: Q(s, a) of (noisy) policy actions, shape (batch, m)
    :param mc_returns: G(s), shape (batch, 1); −inf where unknown (no calibration)
    :param alpha: CQL weight α
    :return: The scalar penalty
    """
    calibrated = th.maximum(q_policy, mc_returns.expand_as(q_policy))
    pushed_down = th.logsumexp(th.cat([q_random, calibrated], dim=1), dim=1, keepdim=True)
    return alpha * (pushed_down - q_data).mean()


def bc_q_actor_loss(
    q_values: th.Tensor, actions: th.Tensor, batch_actions: th.Tensor, bc_weight: float, q_weight: float
) -> th.Tensor:
    """
    ConRFT's actor loss: ``bc_weight·mean‖π(s) − a‖² + q_weight·mean(−Q(s, π(s)))`` over the whole batch,
    online and intervention transitions alike (ConRFT has no state-wise weighting, unlike SiLRI's λ(s)).

    :param q_values: Q(s, π(s)), the minimum over the twin critics, shape (batch, 1)
    :param actions: π(s) over the continuous action dimensions, shape (batch, n)
    :param batch_actions: The batch's stored actions, shape (batch, n)
    :param bc_weight: Weight of the behavior-cloning term
    :param q_weight: Weight of the Q term
    :return: The scalar loss
    """
    bc = squared_action_distance(actions, batch_actions).mean()
    return bc_weight * bc + q_weight * (-q_values).mean()


class ConRFT(InterventionTD3):
    """
    ConRFT on the shared actor, critics and buffers, state-based. Stage 1 (offline, once, at the first learner step
    after demonstrations arrive): ``offline_steps`` of Cal-QL critic learning and pure behavior cloning of the
    actor on D_I. Stage 2 (online, with the human in the loop): TD learning on the D_R + D_I batch and the
    actor loss ``bc_weight·BC + q_weight·(−Q)`` over that batch.

    Paper: Chen et al., 2025, https://arxiv.org/abs/2502.05450; Cal-QL: Nakamoto et al., 2023,
    https://arxiv.org/abs/2303.05479

    Simplified from the paper, because the paper's parts do not exist here: no VLA backbone (an MLP or CNN
    actor), and the consistency-policy head is replaced by SiLRI's deterministic tanh actor with Gaussian
    exploration, so the consistency loss becomes the squared-error BC loss; Cal-QL's CQL term is the
    logsumexp over random and policy actions without importance weights. It builds no β or λ.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from
    :param offline_steps: Stage-1 learner steps on the demonstrations
    :param cql_alpha: α of the Cal-QL penalty (stage 1)
    :param cql_n_actions: Random and policy actions per state in the penalty (each)
    :param offline_bc_weight: BC weight of the actor in stage 1
    :param offline_q_weight: Q weight of the actor in stage 1
    :param bc_weight: BC weight of the actor online (the SiLRI paper runs ConRFT with 0.5)
    :param q_weight: Q weight of the actor online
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

    RESUMED_COUNTERS: ClassVar[tuple[str, ...]] = (*InterventionTD3.RESUMED_COUNTERS, "_offline_done")
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str,
        offline_steps: int = 2_000,
        cql_alpha: float = 0.1,
        cql_n_actions: int = 10,
        offline_bc_weight: float = 1.0,
        offline_q_weight: float = 0.0,
        bc_weight: float = 0.5,
        q_weight: float = 1.0,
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
        if offline_steps < 0 or cql_n_actions < 1 or cql_alpha < 0:
            raise ValueError(
                f"need offline_steps >= 0, cql_n_actions >= 1 and cql_alpha >= 0, got {offline_steps}, "
                f"{cql_n_actions} and {cql_alpha}"
            )
        self.offline_steps = offline_steps
        self.cql_alpha = cql_alpha
        self.cql_n_actions = cql_n_actions
        self.offline_bc_weight = offline_bc_weight
        self.offline_q_weight = offline_q_weight
        self.bc_weight = bc_weight
        self.q_weight = q_weight
        self._offline_done = False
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
            scaling_kwargs=scaling_kwargs,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    # ------------------------------------------------------------------ data

    def _intervention_row_extras(self) -> dict[str, float]:
        # Cal-QL's lower bound for each row of D_I. An online takeover is no part of a complete demonstration
        # episode: its return is unknown, so its bound is −inf (no bound).
        return {MC_RETURN: -np.inf}

    def _episode_row_extras(self, episode: Episode) -> dict[str, np.ndarray]:
        return {MC_RETURN: monte_carlo_returns(episode.rewards, episode.terminations, self.gamma)}

    @property
    def mc_returns(self) -> np.ndarray:
        """Cal-QL's Monte-Carlo return of each row of D_I (−inf for online takeovers and rows never written)."""
        return self.intervention_replay.extras[MC_RETURN]

    def _sample_demonstrations(self) -> tuple[Samples, th.Tensor]:
        data, columns = self.intervention_replay.sample_interventions(
            self.intervention_batch_size, env=self._vec_normalize_env, device=self.device
        )
        return data, columns[MC_RETURN]

    # ------------------------------------------------------------------ learning

    def _noisy_policy_actions(self, obs: Any, n: int) -> th.Tensor:
        """n noisy policy actions per state, shape (batch * n, action dim), repeated state-major."""
        with th.no_grad():
            actions = self.actor(obs).repeat_interleave(n, dim=0)
            actions = (actions + th.randn_like(actions) * self.exploration_noise_std * 2).clamp(-1.0, 1.0)
        return actions

    def _repeat(self, obs: Any, n: int) -> Any:
        if isinstance(obs, dict):
            return {key: value.repeat_interleave(n, dim=0) for key, value in obs.items()}
        return obs.repeat_interleave(n, dim=0)

    def _calql_critic_step(self, data: Samples, mc_returns: th.Tensor) -> dict[str, Statistic]:
        batch, n = data.actions.shape[0], self.cql_n_actions
        loss, q_data = self._critic_td_loss(data)
        repeated = self._repeat(data.observations, n)
        random_actions = th.empty((batch * n, data.actions.shape[1]), device=self.device).uniform_(-1.0, 1.0)
        q_random = self.critic(repeated, random_actions)
        q_policy = self.critic(repeated, self._noisy_policy_actions(data.observations, n))
        penalty = sum(
            calibrated_cql_penalty(q_k, q_r.reshape(batch, n), q_p.reshape(batch, n), mc_returns, self.cql_alpha)
            for q_k, q_r, q_p in zip(q_data, q_random, q_policy, strict=True)
        )
        total = loss + penalty
        self._optimize(total, self.critic.optimizer)
        return {"critic_loss": loss.detach(), "cql_penalty": penalty.detach()}

    def _bc_q_actor_step(self, data: Samples, bc_weight: float, q_weight: float) -> dict[str, Statistic]:
        n_continuous = self.policy.n_continuous_actions
        actions = self.actor(data.observations)
        q_input = self.policy.with_gripper_command(actions, data.observations)
        with frozen(self.critic, keep=self.actor):
            q_values = th.min(th.cat(self.critic(data.observations, q_input), dim=1), dim=1, keepdim=True).values
        loss = bc_q_actor_loss(q_values, actions[:, :n_continuous], data.actions[:, :n_continuous], bc_weight, q_weight)
        self._optimize(loss, self.actor.optimizer)
        if self.gripper is not None:
            self._gripper_step(data)
        return {"actor_loss": loss.detach(), "q_mean": q_values.detach().mean()}

    def pretrain_offline(self, gradient_steps: int) -> None:
        """
        Stage 1: Cal-QL critic and BC(+Q) actor on D_I alone.

        :param gradient_steps: Number of learner steps
        """
        stats: dict[str, list[Statistic]] = defaultdict(list)
        for _ in range(gradient_steps):
            data, mc_returns = self._sample_demonstrations()
            append_statistics(stats, self._calql_critic_step(data, mc_returns))
            append_statistics(stats, self._bc_q_actor_step(data, self.offline_bc_weight, self.offline_q_weight))
            self._update_targets()
            self.n_pretrain_updates += 1
        for key, value in statistic_means(stats).items():
            self.logger.record(f"offline/{key}", value)

    @counts_learner_time
    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        if not self._offline_done and self.intervention_buffer.size() > 0:
            self.pretrain_offline(self.offline_steps)
            self._offline_done = True
        if not self._has_learning_data():
            return
        stats: dict[str, list[Statistic]] = defaultdict(list)
        for data in self._learner_steps(gradient_steps, self.critic_updates_per_step, batch_size, stats):
            append_statistics(stats, self._bc_q_actor_step(data, self.bc_weight, self.q_weight))
            self.n_actor_updates += 1
            if self.target_update == "learner_step":
                self._update_targets()
        self._record_train_stats(stats)
