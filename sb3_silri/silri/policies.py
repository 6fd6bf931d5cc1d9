"""Policies for SiLRI: TD3's actor and twin critics and the optional discrete gripper head
(:class:`~sb3_silri.common.policies.InterventionTD3Policy`) plus the behavior network β and the Lagrange network λ(s),
each with its own features extractor and optimizer."""

import math
from typing import Any

import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.torch_layers import CombinedExtractor, NatureCNN
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_silri.common.policies import (
    GripperNetwork,
    InterventionTD3Policy,
    StateHead,
    attributes,
    validate_gripper_commands,
    with_features_extractor,
)

__all__ = [
    "BehaviorNetwork",
    "CnnPolicy",
    "GripperNetwork",
    "LagrangeNetwork",
    "MlpPolicy",
    "MultiInputPolicy",
    "SiLRIPolicy",
    "validate_gripper_commands",
]

#: Bounds of β's standard deviation in the normalised action space [-1, 1]. The ceiling matters: without
#: it a few outlying interventions inflate σβ, and with it the tolerance κ·σ̄β, without limit.
BEHAVIOR_STD_MIN = 1e-5
BEHAVIOR_STD_MAX = 2.0


class BehaviorNetwork(StateHead):
    """
    Gaussian reference policy β(a|s) fitted to human interventions: a ``tanh`` mean μβ(s) and a learned,
    state-dependent diagonal standard deviation σβ(s), both over the continuous action dimensions.

    :param n_continuous_actions: Number of continuous action dimensions that β models
    :param kwargs: Arguments of the shared network body (spaces, net_arch, features extractor, ...)
    """

    def __init__(self, n_continuous_actions: int, **kwargs: Any):
        super().__init__(**kwargs)
        self.n_continuous_actions = n_continuous_actions
        self.mean_head = nn.Linear(self.latent_dim, n_continuous_actions)
        self.log_std_head = nn.Linear(self.latent_dim, n_continuous_actions)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "n_continuous_actions": self.n_continuous_actions}

    def forward(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """
        :param obs: Observations
        :return: Mean μβ(s) in (-1, 1) and standard deviation σβ(s), each of shape (batch, n_continuous_actions)
        """
        latent = self._latent(obs)
        log_std = self.log_std_head(latent).clamp(math.log(BEHAVIOR_STD_MIN), math.log(BEHAVIOR_STD_MAX))
        return th.tanh(self.mean_head(latent)), log_std.exp()


#: How the output layer of λ(s) starts: "zero" (every state at softplus(0) = ln 2; the paper is silent, and this was
#: our first reading) or "orthogonal" (the authors' released code: λ(s) starts state-dependent, around softplus(N(0, 1))).
LAGRANGE_OUTPUT_INITS = ("zero", "orthogonal")


class LagrangeNetwork(StateHead):
    """
    State-wise Lagrange multiplier λ(s) ≥ 0 (Softplus output).

    :param output_init: How the output layer starts, one of :data:`LAGRANGE_OUTPUT_INITS`: ``"zero"`` gives every
        state the same multiplier ln 2; ``"orthogonal"`` (the released code's) a state-dependent one
    :param kwargs: Arguments of the shared network body (spaces, net_arch, features extractor, ...)
    """

    def __init__(self, output_init: str = "zero", **kwargs: Any):
        if output_init not in LAGRANGE_OUTPUT_INITS:
            raise ValueError(f"lagrange_output_init must be one of {LAGRANGE_OUTPUT_INITS}, got {output_init!r}")
        super().__init__(**kwargs)
        self.output_init = output_init
        self.output = nn.Linear(self.latent_dim, 1)
        if output_init == "zero":
            nn.init.zeros_(self.output.weight)
        else:
            nn.init.orthogonal_(self.output.weight)
        nn.init.zeros_(self.output.bias)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "output_init": self.output_init}

    def logit(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations
        :return: z(s), the pre-activation of λ(s) = softplus(z(s)), shape (batch, 1)
        """
        return self.output(self._latent(obs))

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations
        :return: λ(s) of shape (batch, 1)
        """
        return F.softplus(self.logit(obs))


class SiLRIPolicy(InterventionTD3Policy):
    """
    Policy class for SiLRI: :class:`~sb3_silri.common.policies.InterventionTD3Policy` (TD3's deterministic ``tanh``
    actor and twin critics with targets, and optionally a discrete gripper head) plus the behavior network β and the
    Lagrange network λ(s), each with its own features extractor and optimizer.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule of the actor and the critics
    :param behavior_net_arch: Hidden layer sizes of β and of the gripper head
    :param lagrange_net_arch: Hidden layer sizes of λ
    :param behavior_learning_rate: Learning rate of β and of the gripper head (fixed, paper: 3e-4)
    :param lagrange_learning_rate: Learning rate of λ, slow on purpose (paper: 0.01 × the critic's, 3e-6)
    :param lagrange_output_init: How λ's output layer starts, one of :data:`LAGRANGE_OUTPUT_INITS`
    :param kwargs: Every other argument of :class:`~sb3_silri.common.policies.InterventionTD3Policy` (``layer_norm``
        applies to β and λ too)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        behavior_net_arch: list[int] | None = None,
        lagrange_net_arch: list[int] | None = None,
        behavior_learning_rate: float = 3e-4,
        lagrange_learning_rate: float = 3e-6,
        lagrange_output_init: str = "orthogonal",
        **kwargs: Any,
    ):
        if lagrange_output_init not in LAGRANGE_OUTPUT_INITS:
            raise ValueError(f"lagrange_output_init must be one of {LAGRANGE_OUTPUT_INITS}, got {lagrange_output_init!r}")
        self.lagrange_net_arch = lagrange_net_arch
        self.lagrange_learning_rate = lagrange_learning_rate
        self.lagrange_output_init = lagrange_output_init
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            behavior_net_arch=behavior_net_arch,
            behavior_learning_rate=behavior_learning_rate,
            **kwargs,
        )

    def _build(self, lr_schedule: Schedule) -> None:
        # Actor and critics first, then β, λ and the gripper head: the order in which they draw their initial weights.
        TD3Policy._build(self, lr_schedule)
        self.behavior = BehaviorNetwork(
            **self._head_kwargs(self.behavior_net_arch), n_continuous_actions=self.n_continuous_actions
        ).to(self.device)
        self.behavior.optimizer = self.optimizer_class(
            self.behavior.parameters(), lr=self.behavior_learning_rate, **self.optimizer_kwargs
        )
        self.lagrange = LagrangeNetwork(**self._head_kwargs(self.lagrange_net_arch), output_init=self.lagrange_output_init).to(
            self.device
        )
        self.lagrange.optimizer = self.optimizer_class(
            self.lagrange.parameters(), lr=self.lagrange_learning_rate, **self.optimizer_kwargs
        )
        self._build_gripper()

    def _get_constructor_parameters(self) -> dict[str, Any]:
        names = ("lagrange_net_arch", "lagrange_learning_rate", "lagrange_output_init")
        return {**super()._get_constructor_parameters(), **attributes(self, *names)}

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        self.behavior.set_training_mode(mode)
        self.lagrange.set_training_mode(mode)


MlpPolicy = SiLRIPolicy
CnnPolicy = with_features_extractor(SiLRIPolicy, NatureCNN, "CnnPolicy")
MultiInputPolicy = with_features_extractor(SiLRIPolicy, CombinedExtractor, "MultiInputPolicy")
