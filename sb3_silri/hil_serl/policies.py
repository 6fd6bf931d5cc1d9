"""HIL-SERL's policies: SB3's SAC actor with RLPD's LayerNorm critics (Linear → LayerNorm → ReLU)."""

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.sac.policies import SACPolicy
from torch import nn


class LayerNormContinuousCritic(ContinuousCritic):
    """
    SB3's twin Q-networks with a LayerNorm after every hidden linear layer, as RLPD (Ball et al., 2023)
    and HIL-SERL build their critics: it keeps Q from diverging when half of every batch is off-policy data.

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
            layers = create_mlp(features_dim + action_dim, 1, net_arch, activation_fn, post_linear_modules=[nn.LayerNorm])
            q_network = nn.Sequential(*layers)
            self.add_module(f"qf{index}", q_network)  # replaces the plain MLP registered under the same name
            self.q_networks.append(q_network)


class HILSERLPolicy(SACPolicy):
    """
    SAC policy with :class:`LayerNormContinuousCritic` critics; every other argument is ``SACPolicy``'s.
    The default network size is SiLRI's, [256, 256] ("identical network architectures").
    """

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormContinuousCritic(**critic_kwargs).to(self.device)


MlpPolicy = HILSERLPolicy


class CnnPolicy(HILSERLPolicy):
    """:class:`HILSERLPolicy` with SB3's NatureCNN features extractor (image observations)."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class MultiInputPolicy(HILSERLPolicy):
    """:class:`HILSERLPolicy` with SB3's CombinedExtractor (dict observations: images and state)."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)
