"""Policies for SiLRI: TD3's actor and twin critics plus the behavior network β, the Lagrange network λ(s)
and an optional discrete gripper head, each with its own features extractor and optimizer."""

import itertools
import math
from typing import Any

import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, ContinuousCritic
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn

from sb3_silri.common.policies import LayerNormContinuousCritic, LayerNormTD3Actor, hidden_layer_modules

#: Bounds of β's standard deviation in the normalised action space [-1, 1]. The ceiling matters: without
#: it a few outlying interventions inflate σβ, and with it the tolerance κ·σ̄β, without limit.
BEHAVIOR_STD_MIN = 1e-5
BEHAVIOR_STD_MAX = 2.0


class _StateHead(BaseModel):
    """
    A network of its own over the observations: a features extractor, an MLP, and whatever head a
    subclass puts on top of ``latent_dim`` features.

    :param observation_space: Observation space
    :param action_space: Action space
    :param net_arch: Hidden layer sizes
    :param features_extractor: Features extractor of this network alone
    :param features_dim: Number of features it outputs
    :param activation_fn: Activation function
    :param normalize_images: Whether to divide images by 255
    :param layer_norm: Whether every hidden linear layer is followed by a LayerNorm
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        layer_norm: bool = False,
    ):
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.layer_norm = layer_norm
        self.latent = nn.Sequential(
            *create_mlp(features_dim, -1, net_arch, activation_fn, post_linear_modules=hidden_layer_modules(layer_norm))
        )
        self.latent_dim = net_arch[-1] if len(net_arch) > 0 else features_dim

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                activation_fn=self.activation_fn,
                features_extractor=self.features_extractor,
                layer_norm=self.layer_norm,
            )
        )
        return data

    def _latent(self, obs: PyTorchObs) -> th.Tensor:
        return self.latent(self.extract_features(obs, self.features_extractor))


class BehaviorNetwork(_StateHead):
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


class LagrangeNetwork(_StateHead):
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


def validate_gripper_commands(commands: tuple[float, ...] | list[float]) -> tuple[float, ...]:
    """
    :param commands: Discrete gripper commands in the normalised action space
    :return: The commands as a tuple of floats
    :raises ValueError: Unless there are at least two, strictly increasing, inside [-1, 1]
    """
    values = tuple(float(command) for command in commands)
    if len(values) < 2 or any(b <= a for a, b in itertools.pairwise(values)) or values[0] < -1 or values[-1] > 1:
        raise ValueError(
            f"gripper_commands must be at least two increasing values in [-1, 1] (normalised action units), got "
            f"{commands!r}: use (-1, 1) for close / open or (-1, 0, 1) for close / stay / open"
        )
    return values


class GripperNetwork(_StateHead):
    """
    Discrete gripper head: logits over a fixed set of gripper commands for the last action dimension, trained only
    by behavior cloning on the intervention buffer; the executed command is the argmax.

    The commands are values of the normalised action space. With SB3's scaling a gripper range [low, high]
    maps to [-1, 1], so the two commands (-1, +1) are close / open on a [-1, 1] gripper (the Fetch tasks, this
    package's convention: +1 opens), and (-1, 0, +1) are gym-hil's 0 / 1 / 2 on its [0, 2] gripper.

    :param commands: The normalised gripper commands, increasing, in [-1, 1]
    :param kwargs: Arguments of the shared network body (spaces, net_arch, features extractor, ...)
    """

    def __init__(self, commands: tuple[float, ...], **kwargs: Any):
        super().__init__(**kwargs)
        self.commands = tuple(float(command) for command in commands)
        self.logits = nn.Linear(self.latent_dim, len(self.commands))
        # A buffer, not a parameter: it follows .to(device) and is saved, but no optimizer sees it.
        self.register_buffer("command_values", th.tensor(self.commands, dtype=th.float32))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "commands": self.commands}

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations
        :return: Logits of shape (batch, n_commands): index i is the command ``commands[i]``
        """
        return self.logits(self._latent(obs))

    def command(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: Observations
        :return: The argmax gripper command in the normalised action space, shape (batch, 1)
        """
        return self.command_values[self(obs).argmax(dim=1)].unsqueeze(1)

    def command_index(self, gripper_actions: th.Tensor) -> th.Tensor:
        """
        :param gripper_actions: Normalised gripper actions (a person's, possibly between commands), shape (batch,)
        :return: The index of the nearest command (the class a cross-entropy target needs), shape (batch,)
        """
        return (gripper_actions.unsqueeze(1) - self.command_values).abs().argmin(dim=1)


class SiLRIPolicy(TD3Policy):
    """
    Policy class for SiLRI: TD3's deterministic ``tanh`` actor and twin critics (with targets), plus the
    behavior network β, the Lagrange network λ(s) and, optionally, a discrete gripper head.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule of the actor and the critics
    :param net_arch: Hidden layer sizes of the actor and critics (list, or dict with ``pi`` and ``qf``)
    :param activation_fn: Activation function
    :param features_extractor_class: Features extractor class, instantiated once per network
    :param features_extractor_kwargs: Keyword arguments for the features extractor
    :param normalize_images: Whether to divide images by 255
    :param optimizer_class: Optimizer class of every network
    :param optimizer_kwargs: Keyword arguments of the optimizers, excluding the learning rate
    :param n_critics: Number of critics
    :param share_features_extractor: Must stay False: SiLRI gives every network its own extractor
    :param behavior_net_arch: Hidden layer sizes of β and of the gripper head
    :param lagrange_net_arch: Hidden layer sizes of λ
    :param behavior_learning_rate: Learning rate of β and of the gripper head (fixed, paper: 3e-4)
    :param lagrange_learning_rate: Learning rate of λ, slow on purpose (paper: 0.01 × the critic's, 3e-6)
    :param discrete_gripper: Whether the last action dimension is a discrete gripper command from its own head
    :param gripper_commands: The discrete gripper's commands in the normalised action space, increasing, in [-1, 1]:
        (-1, 1) for close / open on a [-1, 1] gripper, (-1, 0, 1) for close / stay / open on gym-hil's [0, 2]
        gripper (0 / 1 / 2 after SB3's unscaling)
    :param layer_norm: Whether every hidden layer of every network (actor, critics, β, λ, gripper head) is followed
        by a LayerNorm, as in the authors' released code (with ``activation_fn=nn.SiLU``: their Linear → LayerNorm
        → SiLU); the paper is silent. False: plain MLPs
    :param lagrange_output_init: How λ's output layer starts, one of :data:`LAGRANGE_OUTPUT_INITS`
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.SiLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        behavior_net_arch: list[int] | None = None,
        lagrange_net_arch: list[int] | None = None,
        behavior_learning_rate: float = 3e-4,
        lagrange_learning_rate: float = 3e-6,
        discrete_gripper: bool = False,
        gripper_commands: tuple[float, ...] = (-1.0, 1.0),
        layer_norm: bool = True,
        lagrange_output_init: str = "orthogonal",
    ):
        if share_features_extractor:
            raise ValueError(
                "SiLRI gives the actor, critic, β and λ their own features extractors: "
                "remove share_features_extractor=True from policy_kwargs."
            )
        if net_arch is None:
            net_arch = [256, 256]
        self.behavior_net_arch = behavior_net_arch
        self.lagrange_net_arch = lagrange_net_arch
        self.behavior_learning_rate = behavior_learning_rate
        self.lagrange_learning_rate = lagrange_learning_rate
        self.discrete_gripper = discrete_gripper
        self.layer_norm = layer_norm
        if lagrange_output_init not in LAGRANGE_OUTPUT_INITS:
            raise ValueError(f"lagrange_output_init must be one of {LAGRANGE_OUTPUT_INITS}, got {lagrange_output_init!r}")
        self.lagrange_output_init = lagrange_output_init
        if discrete_gripper and action_space.shape[0] < 2:
            raise ValueError("discrete_gripper=True needs at least one continuous action dimension besides the gripper")
        self.gripper_commands = validate_gripper_commands(gripper_commands)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=False,
        )

    @property
    def n_continuous_actions(self) -> int:
        """Number of action dimensions trained by the actor loss (all but the gripper when it is discrete)."""
        return self.action_space.shape[0] - int(self.discrete_gripper)

    def _head_kwargs(self, net_arch: list[int] | None) -> dict[str, Any]:
        kwargs = self._update_features_extractor(self.net_args, None)
        kwargs["net_arch"] = list(self.actor_kwargs["net_arch"]) if net_arch is None else list(net_arch)
        kwargs["layer_norm"] = self.layer_norm
        return kwargs

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        if not self.layer_norm:
            return super().make_actor(features_extractor)
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return LayerNormTD3Actor(**actor_kwargs).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        if not self.layer_norm:
            return super().make_critic(features_extractor)
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormContinuousCritic(**critic_kwargs).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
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
        self.gripper: GripperNetwork | None = None
        if self.discrete_gripper:
            self.gripper = GripperNetwork(commands=self.gripper_commands, **self._head_kwargs(self.behavior_net_arch)).to(
                self.device
            )
            self.gripper.optimizer = self.optimizer_class(
                self.gripper.parameters(), lr=self.behavior_learning_rate, **self.optimizer_kwargs
            )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                behavior_net_arch=self.behavior_net_arch,
                lagrange_net_arch=self.lagrange_net_arch,
                behavior_learning_rate=self.behavior_learning_rate,
                lagrange_learning_rate=self.lagrange_learning_rate,
                discrete_gripper=self.discrete_gripper,
                gripper_commands=self.gripper_commands,
                layer_norm=self.layer_norm,
                lagrange_output_init=self.lagrange_output_init,
            )
        )
        return data

    def with_gripper_command(self, actions: th.Tensor, obs: PyTorchObs) -> th.Tensor:
        """
        Replace the last action dimension by the gripper head's argmax command (no-op without a gripper head).

        :param actions: Normalised actions from the actor, shape (batch, action_dim)
        :param obs: The observations they were computed from
        :return: Actions whose last dimension is one of the gripper commands when the gripper is discrete
        """
        if self.gripper is None:
            return actions
        return th.cat([actions[:, :-1], self.gripper.command(obs)], dim=1)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.with_gripper_command(self.actor(observation), observation)

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        self.behavior.set_training_mode(mode)
        self.lagrange.set_training_mode(mode)
        if self.gripper is not None:
            self.gripper.set_training_mode(mode)


MlpPolicy = SiLRIPolicy


class CnnPolicy(SiLRIPolicy):
    """
    SiLRI policy for image observations: :class:`SiLRIPolicy` with a NatureCNN per network.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule of the actor and the critics
    :param features_extractor_class: Features extractor class (NatureCNN)
    :param kwargs: Every other argument of :class:`SiLRIPolicy`
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN,
        **kwargs: Any,
    ):
        super().__init__(
            observation_space, action_space, lr_schedule, features_extractor_class=features_extractor_class, **kwargs
        )


class MultiInputPolicy(SiLRIPolicy):
    """
    SiLRI policy for dict observations (state vectors and camera images together): :class:`SiLRIPolicy` with
    a CombinedExtractor (NatureCNN per image key, flatten per vector key) per network.

    :param observation_space: Dict observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule of the actor and the critics
    :param features_extractor_class: Features extractor class (CombinedExtractor)
    :param kwargs: Every other argument of :class:`SiLRIPolicy`
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        **kwargs: Any,
    ):
        super().__init__(
            observation_space, action_space, lr_schedule, features_extractor_class=features_extractor_class, **kwargs
        )
