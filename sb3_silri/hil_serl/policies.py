"""HIL-SERL's policies: SB3's SAC actor with RLPD's LayerNorm critics (Linear → LayerNorm → activation)."""

from typing import Any

import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, NatureCNN
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from sb3_silri.common.policies import (
    LayerNormActorMixin,
    LayerNormContinuousCritic,
    LayerNormSACActor,
    validate_critic_dropout,
)
from sb3_silri.common.updates import fused_adam_kwargs


class HILSERLPolicy(LayerNormActorMixin, SACPolicy):
    """
    SAC policy with :class:`LayerNormContinuousCritic` critics (always: they are RLPD's and HIL-SERL's) and, by
    default, Linear → LayerNorm → SiLU in the actor too, as the SiLRI authors build their SAC and SiLRI's networks
    (``layer_norm=False, activation_fn=nn.ReLU`` gives SB3's plain actor, the serl code's). The default network
    size is SiLRI's, [256, 256] ("identical network architectures").

    :param args: The positional arguments of ``SACPolicy``
    :param layer_norm: Whether the actor's hidden layers are followed by a LayerNorm too
    :param critic_dropout: DroQ's dropout rate in the critics' hidden layers, before their LayerNorm (0: none;
        DroQ: 0.01)
    :param activation_fn: Activation function of actor and critics
    :param optimizer_class: Optimizer class of actor and critics
    :param optimizer_kwargs: Its arguments; Adam gets its fused kernel unless ``fused`` or ``foreach`` is given
    :param kwargs: Every other argument of ``SACPolicy``
    """

    layer_norm_actor_class = LayerNormSACActor

    def __init__(
        self,
        *args: Any,
        layer_norm: bool = True,
        critic_dropout: float = 0.0,
        activation_fn: type[nn.Module] = nn.SiLU,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ):
        self.layer_norm = layer_norm
        self.critic_dropout = validate_critic_dropout(critic_dropout)
        super().__init__(
            *args,
            activation_fn=activation_fn,
            optimizer_class=optimizer_class,
            optimizer_kwargs=fused_adam_kwargs(optimizer_class, optimizer_kwargs),
            **kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "layer_norm": self.layer_norm, "critic_dropout": self.critic_dropout}

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormContinuousCritic(dropout=self.critic_dropout, **critic_kwargs).to(self.device)


MlpPolicy = HILSERLPolicy


class CnnPolicy(HILSERLPolicy):
    """:class:`HILSERLPolicy` with SB3's NatureCNN features extractor (image observations)."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class MultiInputPolicy(HILSERLPolicy):
    """:class:`HILSERLPolicy` with SB3's CombinedExtractor (dict observations: images and state)."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)
