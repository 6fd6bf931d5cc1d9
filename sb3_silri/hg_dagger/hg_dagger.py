"""HG-DAgger (human-gated DAgger): behavior cloning on the demonstrations and the human's takeovers only."""

from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3.common.policies import BasePolicy

from sb3_silri.common.interventions import counts_learner_time
from sb3_silri.hg_dagger.policies import CnnPolicy, MlpPolicy, MultiInputPolicy
from sb3_silri.silri.silri import SiLRI, squared_action_distance


def behavior_cloning_loss(actions: th.Tensor, human_actions: th.Tensor) -> th.Tensor:
    """
    HG-DAgger's objective (Kelly et al., 2019, the SiLRI paper's HG-DAgger baseline): the deterministic policy
    regresses onto the human's actions on D_I, ``mean ‖π(s) − a_human‖²``.

    :param actions: π(s) over the continuous action dimensions, shape (batch, n)
    :param human_actions: The human's (normalised) actions, shape (batch, n)
    :return: The scalar loss
    """
    return squared_action_distance(actions, human_actions).mean()


class HGDAgger(SiLRI):
    """
    HG-DAgger with SiLRI's networks, buffers, info contract and hyperparameters: every learner step fits
    the actor to the human's actions in D_I (demonstrations and intervention segments) and nothing else;
    no critic, no β, no λ is trained. The robot's own transitions still go to D_R, unused for learning,
    so that runs compare like for like.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from
    :param kwargs: Every argument of :class:`SiLRI` (``batch_size`` only sizes D_R's sampling, which is
        unused; ``intervention_batch_size`` is the behavior-cloning batch)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }

    def __init__(self, policy: str | type[BasePolicy], env: Any, **kwargs: Any):
        kwargs.setdefault("exploration_noise_std", 0.0)
        super().__init__(policy, env, **kwargs)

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
            data = self.intervention_buffer.sample(self.intervention_batch_size, env=self._vec_normalize_env)
            loss = behavior_cloning_loss(self.actor(data.observations)[:, :n_continuous], data.actions[:, :n_continuous])
            self._optimize(loss, self.actor.optimizer)
            self.n_actor_updates += 1
            losses.append(loss.item())
            if self.gripper is not None:
                gripper_losses.append(self._gripper_step(data))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/bc_loss", float(np.mean(losses)))
        if gripper_losses:
            self.logger.record("train/gripper_loss", float(np.mean(gripper_losses)))
        self.logger.record("train/intervention_buffer_size", self.intervention_buffer.size())
