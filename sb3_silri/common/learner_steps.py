"""The learner steps of every algorithm of this package: critic updates on fresh D_R + D_I batches, the actor's step
on the last of them, the scaling options' resets caught up inside the same call, each optimizer step clipped and its
gradient norm kept for the health probe, and the statistics logged under ``train/``."""

from collections.abc import Iterator
from typing import Any

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_silri.common.buffers import Samples
from sb3_silri.common.scaling import Scaling, decay_weights, reset_networks
from sb3_silri.common.updates import Statistic, statistic_means


class LearnerStepsMixin:
    """
    The update loop an algorithm's ``train`` runs (:meth:`_learner_steps`); the host draws the batches
    (:meth:`_sample_learner_batch`) and has its own TD target (:meth:`_critic_step`).
    """

    policy: Any
    replay_buffer: ReplayBuffer | None
    intervention_buffer: ReplayBuffer
    logger: Any
    _n_updates: int
    seed: int | None
    scaling_kwargs: dict[str, Any] | None
    scaling: Scaling
    n_resets: int
    n_catch_up_updates: int
    #: Global gradient-norm bound applied to every optimizer step (None: no clipping).
    max_grad_norm: float | None = None
    #: The means of the last learner step's statistics (losses, λ, slack, ...), as logged under ``train/``.
    last_train_stats: dict[str, float] = {}  # noqa: RUF012  (replaced, never mutated)

    def _sample_learner_batch(self, batch_size: int) -> Samples:
        raise NotImplementedError

    def _optimize(self, loss: th.Tensor, optimizer: th.optim.Optimizer) -> None:
        """
        One gradient step of ``loss`` with ``optimizer``, the gradient's global norm over that optimizer's
        parameters first clipped to ``max_grad_norm`` when it is set (the authors' released code clips every
        optimizer at 40).

        :param loss: A scalar loss
        :param optimizer: The optimizer of the network the loss trains
        """
        optimizer.zero_grad()
        loss.backward()
        parameters = [parameter for group in optimizer.param_groups for parameter in group["params"]]
        # The norm before clipping, kept as a tensor (no device sync here): the health probe reads the last one.
        norm = th.nn.utils.clip_grad_norm_(parameters, self.max_grad_norm if self.max_grad_norm is not None else float("inf"))
        self.__dict__.setdefault("last_grad_norms", {})[self._optimizer_name(optimizer)] = norm.detach()
        if self.scaling.weight_decay and any(optimizer is online.optimizer for online, _ in self._reset_networks()):
            decay_weights(optimizer, self.scaling.weight_decay)
        optimizer.step()

    def _optimizer_name(self, optimizer: th.optim.Optimizer) -> str:
        """:return: Which network ``optimizer`` trains (for the gradient norms the health probe reports)"""
        for name in ("critic", "actor", "lagrange", "behavior", "gripper"):
            network = getattr(self.policy, name, None)
            if network is not None and getattr(network, "optimizer", None) is optimizer:
                return name
        return "temperature" if optimizer is getattr(self, "ent_coef_optimizer", None) else "other"

    def _critic_step(self, data: Samples) -> Statistic:
        """One critic update on ``data``; each algorithm has its own TD target. :return: The critic loss"""
        raise NotImplementedError

    def _learner_steps(
        self, gradient_steps: int, critic_steps: int, batch_size: int, stats: dict[str, list[Statistic]]
    ) -> Iterator[Samples]:
        """
        The learner steps of one ``train`` call, each counted in ``_n_updates``.

        :param gradient_steps: Learner steps
        :param critic_steps: Critic updates per learner step (:meth:`_critic_steps`)
        :param batch_size: D_R's share of each batch
        :param stats: The call's statistics: the critic losses go under ``"critic_loss"``
        :return: Each learner step's last critic batch, for the step's actor (and λ) update
        """
        for _ in range(gradient_steps):
            self._n_updates += 1
            yield self._critic_steps(critic_steps, batch_size, stats["critic_loss"])
            if self.scaling.reset_due(self._n_updates - self.n_catch_up_updates):
                # Fresh actor and critics, trained back on D_R ∪ D_I in this same call: the robot never runs them fresh.
                reset_networks(self._reset_networks())
                self.n_resets += 1
                for _ in range(self.scaling.reset_catch_up):
                    self._n_updates += 1
                    self.n_catch_up_updates += 1
                    yield self._critic_steps(critic_steps, batch_size, stats["critic_loss"])

    def _setup_scaling(self) -> None:
        """The target subset, reset schedule and weight decay of ``scaling_kwargs`` (:mod:`sb3_silri.common.scaling`)."""
        n_critics = getattr(getattr(self.policy, "critic", None), "n_critics", 1)
        self.scaling = Scaling.from_kwargs(self.scaling_kwargs, n_critics, self.seed)
        self.__dict__.setdefault("n_resets", 0)
        self.__dict__.setdefault("n_catch_up_updates", 0)

    def _reset_networks(self) -> list[tuple[th.nn.Module, th.nn.Module | None]]:
        """:return: What a reset starts afresh: the actor and the critics, with their targets (TD3-style) or without"""
        return [(self.actor, getattr(self, "actor_target", None)), (self.critic, self.critic_target)]

    def _critic_steps(self, n_steps: int, batch_size: int, losses: list[Statistic]) -> Samples:
        """
        ``n_steps`` critic updates, each on a fresh D_R + D_I batch (the released code's update-to-data ratio).

        :param n_steps: Critic updates
        :param batch_size: D_R's share of each batch
        :param losses: Where each critic loss is appended
        :return: The last batch: the actor (and λ) step of the same learner step trains on it, as in the released code
        """
        for _ in range(n_steps):
            data = self._sample_learner_batch(batch_size)
            losses.append(self._critic_step(data))
        return data

    def _record_train_stats(self, stats: dict[str, list[Statistic]]) -> None:
        """Log the learner step's statistics (means over the gradient steps) and both buffers' sizes."""
        logger = self.logger
        logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        # Kept on the model as well: the metrics callback reads the last learner step's λ from here, not from the logger.
        self.last_train_stats = statistic_means(stats)
        for key, value in self.last_train_stats.items():
            logger.record(f"train/{key}", value)
        replay_buffer = self.replay_buffer
        logger.record("train/online_buffer_size", replay_buffer.size() if replay_buffer is not None else 0)
        logger.record("train/intervention_buffer_size", self.intervention_buffer.size())

    def _has_learning_data(self) -> bool:
        """Right after ``load()`` both buffers are empty: nothing to learn from yet."""
        replay_buffer = self.replay_buffer
        return (replay_buffer is not None and replay_buffer.size() > 0) or self.intervention_buffer.size() > 0
