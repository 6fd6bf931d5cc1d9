"""HIL-SERL's policies: SB3's SAC actor with RLPD's LayerNorm critics (Linear → LayerNorm → activation)."""

from typing import Any

from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, NatureCNN
from stable_baselines3.sac.policies import Actor, SACPolicy

from sb3_silri.common.policies import LayerNormContinuousCritic, LayerNormSACActor


class HILSERLPolicy(SACPolicy):
    """
    SAC policy with :class:`LayerNormContinuousCritic` critics (always: they are RLPD's and HIL-SERL's) and,
    with ``layer_norm=True``, a LayerNorm actor as well, as the SiLRI authors build their SAC (pass
    ``activation_fn=nn.SiLU`` too for their Linear → LayerNorm → SiLU). The default network size is SiLRI's,
    [256, 256] ("identical network architectures").

    :param args: The positional arguments of ``SACPolicy``
    :param layer_norm: Whether the actor's hidden layers are followed by a LayerNorm too
    :param kwargs: Every other argument of ``SACPolicy``
    """

    def __init__(self, *args: Any, layer_norm: bool = False, **kwargs: Any):
        self.layer_norm = layer_norm
        super().__init__(*args, **kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "layer_norm": self.layer_norm}

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        if not self.layer_norm:
            return super().make_actor(features_extractor)
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return LayerNormSACActor(**actor_kwargs).to(self.device)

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
