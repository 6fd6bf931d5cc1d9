"""Network pieces shared by the algorithms' policies: the MLP style (plain, or Linear → LayerNorm → activation
after every hidden layer, as the SiLRI authors' released code builds actor, critics, β and λ), SB3's actor and
critic classes rebuilt in that style, the discrete gripper head, and :class:`InterventionTD3Policy`, the deterministic
actor, twin critics and gripper head that SiLRI, ConRFT and (actor and gripper only) HG-DAgger build on."""

import itertools
from collections.abc import Callable
from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import Actor as SACActor
from stable_baselines3.td3.policies import Actor as TD3Actor
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_silri.common.updates import fused_adam_kwargs


def attributes(owner: object, *names: str) -> dict[str, Any]:
    """:return: The named attributes of ``owner``, for a ``_get_constructor_parameters`` to save beside SB3's"""
    return {name: getattr(owner, name) for name in names}


def hidden_layer_modules(layer_norm: bool) -> list[type[nn.Module]] | None:
    """
    :param layer_norm: Whether every hidden linear layer is followed by a LayerNorm (before its activation)
    :return: ``create_mlp``'s ``post_linear_modules`` for that style (never applied to the output layer)
    """
    return [nn.LayerNorm] if layer_norm else None


def dropout_module(rate: float) -> Callable[[int], nn.Module]:
    """:return: A ``create_mlp`` post-linear module (called with the layer's width, which dropout does not need)"""
    return lambda _width: nn.Dropout(rate)


def validate_critic_dropout(critic_dropout: float, layer_norm: bool = True) -> float:
    """:return: ``critic_dropout``, checked :raises ValueError: Out of [0, 1), or without the LayerNorm it needs"""
    if not 0.0 <= critic_dropout < 1.0:
        raise ValueError(f"policy_kwargs critic_dropout must be in [0, 1) (DroQ: 0.01), got {critic_dropout}")
    if critic_dropout and not layer_norm:
        raise ValueError("policy_kwargs critic_dropout needs layer_norm=True (DroQ's critics): remove layer_norm=False")
    return float(critic_dropout)


class LayerNormContinuousCritic(ContinuousCritic):
    """
    SB3's twin Q-networks with a LayerNorm after every hidden linear layer, as RLPD (Ball et al., 2023), HIL-SERL
    and the SiLRI authors' code build their critics: it keeps Q from diverging when half of every batch is
    off-policy data. With ``dropout``, DroQ's critics (Hiraoka et al., 2022): Linear → Dropout → LayerNorm →
    activation, the dropout active in the critic updates and the actor's loss, off in the target networks (SB3 keeps
    them in eval mode) and wherever the policy is evaluated.

    :param dropout: Dropout rate after every hidden linear layer (0: none; DroQ: 0.01)
    :param kwargs: Every argument of SB3's ``ContinuousCritic`` (keywords)
    """

    def __init__(self, dropout: float = 0.0, **kwargs: Any):
        super().__init__(**kwargs)
        inputs = kwargs["features_dim"] + get_action_dim(self.action_space)
        activation_fn = kwargs.get("activation_fn", nn.ReLU)
        post_linear = [dropout_module(dropout), nn.LayerNorm] if dropout else [nn.LayerNorm]
        self.q_networks = []
        for index in range(self.n_critics):
            layers = create_mlp(inputs, 1, kwargs["net_arch"], activation_fn, post_linear_modules=post_linear)
            q_network = nn.Sequential(*layers)
            self.add_module(f"qf{index}", q_network)  # replaces the plain MLP registered under the same name
            self.q_networks.append(q_network)


class LayerNormTD3Actor(TD3Actor):
    """
    TD3's deterministic ``tanh`` actor with a LayerNorm after every hidden linear layer.

    :param kwargs: Every argument of SB3's TD3 ``Actor``
    """

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        action_dim = get_action_dim(self.action_space)
        self.mu = nn.Sequential(
            *create_mlp(
                self.features_dim,
                action_dim,
                self.net_arch,
                self.activation_fn,
                squash_output=True,
                post_linear_modules=hidden_layer_modules(True),
            )
        )


class LayerNormSACActor(SACActor):
    """
    SAC's squashed-Gaussian actor with a LayerNorm after every hidden linear layer of its trunk.

    :param kwargs: Every argument of SB3's SAC ``Actor``
    """

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        self.latent_pi = nn.Sequential(
            *create_mlp(
                self.features_dim, -1, self.net_arch, self.activation_fn, post_linear_modules=hidden_layer_modules(True)
            )
        )


class StateHead(BaseModel):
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
        names = ("net_arch", "features_dim", "activation_fn", "features_extractor", "layer_norm")
        return {**super()._get_constructor_parameters(), **attributes(self, *names)}

    def _latent(self, obs: PyTorchObs) -> th.Tensor:
        return self.latent(self.extract_features(obs, self.features_extractor))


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


class GripperNetwork(StateHead):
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


class LayerNormActorMixin:
    """
    ``make_actor`` of an SB3 actor-critic policy with a ``layer_norm`` setting: SB3's actor, or with ``layer_norm``
    the policy's :attr:`layer_norm_actor_class` (the same actor with a LayerNorm after every hidden linear layer).
    """

    layer_norm_actor_class: ClassVar[type[nn.Module]]

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Any:
        if not self.layer_norm:  # type: ignore[attr-defined]
            return super().make_actor(features_extractor)  # type: ignore[misc]
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)  # type: ignore[attr-defined]
        return self.layer_norm_actor_class(**actor_kwargs).to(self.device)  # type: ignore[attr-defined]


class InterventionTD3Policy(LayerNormActorMixin, TD3Policy):
    """
    TD3's deterministic ``tanh`` actor and twin critics (with targets), each network with its own features extractor,
    plus, optionally, a discrete gripper head trained by behavior cloning on the intervention buffer: the networks
    that SiLRI (which adds β and λ), ConRFT and HG-DAgger (actor and gripper head only) share.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule of the actor and the critics
    :param net_arch: Hidden layer sizes of the actor and critics (list, or dict with ``pi`` and ``qf``)
    :param activation_fn: Activation function
    :param features_extractor_class: Features extractor class, instantiated once per network
    :param features_extractor_kwargs: Keyword arguments for the features extractor
    :param normalize_images: Whether to divide images by 255
    :param optimizer_class: Optimizer class of every network
    :param optimizer_kwargs: Keyword arguments of the optimizers, excluding the learning rate; Adam gets its fused
        kernel unless ``fused`` or ``foreach`` is given
    :param n_critics: Number of critics
    :param share_features_extractor: Must stay False: every network has its own extractor
    :param behavior_net_arch: Hidden layer sizes of the behavior-cloning heads (the gripper head; SiLRI's β too);
        None: the actor's
    :param behavior_learning_rate: Learning rate of the behavior-cloning heads (fixed)
    :param discrete_gripper: Whether the last action dimension is a discrete gripper command from its own head
    :param gripper_commands: The discrete gripper's commands in the normalised action space, increasing, in [-1, 1]:
        (-1, 1) for close / open on a [-1, 1] gripper, (-1, 0, 1) for close / stay / open on gym-hil's [0, 2]
        gripper (0 / 1 / 2 after SB3's unscaling)
    :param layer_norm: Whether every hidden layer of every network is followed by a LayerNorm, as in the SiLRI
        authors' released code (with ``activation_fn=nn.SiLU``: their Linear → LayerNorm → SiLU). False: plain MLPs
    :param critic_dropout: DroQ's dropout rate in the critics' hidden layers, before their LayerNorm (0: none;
        DroQ: 0.01); it needs ``layer_norm``
    """

    layer_norm_actor_class = LayerNormTD3Actor
    gripper: GripperNetwork | None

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
        behavior_learning_rate: float = 3e-4,
        discrete_gripper: bool = False,
        gripper_commands: tuple[float, ...] = (-1.0, 1.0),
        layer_norm: bool = True,
        critic_dropout: float = 0.0,
    ):
        if share_features_extractor:
            raise ValueError(
                "every network (actor, critics and any head) has its own features extractor here: "
                "remove share_features_extractor=True from policy_kwargs."
            )
        if net_arch is None:
            net_arch = [256, 256]
        self.behavior_net_arch = behavior_net_arch
        self.behavior_learning_rate = behavior_learning_rate
        self.discrete_gripper = discrete_gripper
        self.layer_norm = layer_norm
        self.critic_dropout = validate_critic_dropout(critic_dropout, layer_norm)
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
            optimizer_kwargs=fused_adam_kwargs(optimizer_class, optimizer_kwargs),
            n_critics=n_critics,
            share_features_extractor=False,
        )

    @property
    def n_continuous_actions(self) -> int:
        """Number of action dimensions trained by the actor loss (all but the gripper when it is discrete)."""
        return self.action_space.shape[0] - int(self.discrete_gripper)

    def _head_kwargs(self, net_arch: list[int] | None) -> dict[str, Any]:
        """:return: The constructor arguments of a :class:`StateHead` with its own features extractor"""
        kwargs = self._update_features_extractor(self.net_args, None)
        kwargs["net_arch"] = list(self.actor_kwargs["net_arch"]) if net_arch is None else list(net_arch)
        kwargs["layer_norm"] = self.layer_norm
        return kwargs

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        if not self.layer_norm:
            return super().make_critic(features_extractor)
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormContinuousCritic(dropout=self.critic_dropout, **critic_kwargs).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        self._build_gripper()

    def _build_gripper(self) -> None:
        self.gripper = None
        if self.discrete_gripper:
            self.gripper = GripperNetwork(commands=self.gripper_commands, **self._head_kwargs(self.behavior_net_arch)).to(
                self.device
            )
            self.gripper.optimizer = self.optimizer_class(
                self.gripper.parameters(), lr=self.behavior_learning_rate, **self.optimizer_kwargs
            )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        names = (
            "behavior_net_arch",
            "behavior_learning_rate",
            "discrete_gripper",
            "gripper_commands",
            "layer_norm",
            "critic_dropout",
        )
        return {**super()._get_constructor_parameters(), **attributes(self, *names)}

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
        if self.gripper is not None:
            self.gripper.set_training_mode(mode)


def with_features_extractor(
    policy_class: type[InterventionTD3Policy], features_extractor_class: type[BaseFeaturesExtractor], name: str
) -> type[InterventionTD3Policy]:
    """
    :param policy_class: A policy class of this package
    :param features_extractor_class: The features extractor it should default to (NatureCNN for images,
        CombinedExtractor for dict observations)
    :param name: The new class's name; assign it to that name in ``policy_class``'s module, as SB3's ``CnnPolicy``
        and ``MultiInputPolicy`` are, so that saved models find it
    :return: ``policy_class`` with that default features extractor and nothing else changed
    """

    def __init__(
        self: InterventionTD3Policy,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        features_extractor_class: type[BaseFeaturesExtractor] = features_extractor_class,
        **kwargs: Any,
    ) -> None:
        policy_class.__init__(
            self, observation_space, action_space, lr_schedule, features_extractor_class=features_extractor_class, **kwargs
        )

    extractor = features_extractor_class.__name__
    doc = f"{policy_class.__name__} with a {extractor} per network by default.\n\n    :param kwargs: Every argument of it"
    return type(name, (policy_class,), {"__init__": __init__, "__doc__": doc, "__module__": policy_class.__module__})


#: The networks of ConRFT's and HG-DAgger's base, for state, image and dict observations.
MlpPolicy = InterventionTD3Policy
CnnPolicy = with_features_extractor(InterventionTD3Policy, NatureCNN, "CnnPolicy")
MultiInputPolicy = with_features_extractor(InterventionTD3Policy, CombinedExtractor, "MultiInputPolicy")
