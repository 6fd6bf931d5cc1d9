"""Network pieces shared by the algorithms' policies: the MLP style (plain, or Linear → LayerNorm → activation
after every hidden layer, as the SiLRI authors' released code builds actor, critics, β and λ) and SB3's actor and
critic classes rebuilt in that style."""

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.sac.policies import Actor as SACActor
from stable_baselines3.td3.policies import Actor as TD3Actor
from torch import nn


def hidden_layer_modules(layer_norm: bool) -> list[type[nn.Module]] | None:
    """
    :param layer_norm: Whether every hidden linear layer is followed by a LayerNorm (before its activation)
    :return: ``create_mlp``'s ``post_linear_modules`` for that style (never applied to the output layer)
    """
    return [nn.LayerNorm] if layer_norm else None


class LayerNormContinuousCritic(ContinuousCritic):
    """
    SB3's twin Q-networks with a LayerNorm after every hidden linear layer, as RLPD (Ball et al., 2023), HIL-SERL
    and the SiLRI authors' code build their critics: it keeps Q from diverging when half of every batch is
    off-policy data.

    :param observation_space: Observation space
    :param action_space: Action space
    :param net_arch: Hidden layer sizes of each Q-network
    :param features_extractor: Features extractor of the critic
    :param features_dim: Its output size
    :param activation_fn: Activation function
    :param normalize_images: Whether to divide images by 255
    :param n_critics: Number of Q-networks
    :param share_features_extractor: Whether the features extractor is the actor's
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
        n_critics: int = 2,
        share_features_extractor: bool = True,
    ):
        super().__init__(
            observation_space,
            action_space,
            net_arch,
            features_extractor,
            features_dim,
            activation_fn,
            normalize_images,
            n_critics,
            share_features_extractor,
        )
        action_dim = get_action_dim(self.action_space)
        self.q_networks = []
        for index in range(n_critics):
            layers = create_mlp(
                features_dim + action_dim, 1, net_arch, activation_fn, post_linear_modules=hidden_layer_modules(True)
            )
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
