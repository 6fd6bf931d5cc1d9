from sb3_silri.hil_serl.hil_serl import HILSERL, soft_actor_loss, soft_td_loss, temperature_loss
from sb3_silri.hil_serl.policies import CnnPolicy, HILSERLPolicy, LayerNormContinuousCritic, MlpPolicy, MultiInputPolicy

__all__ = [
    "HILSERL",
    "CnnPolicy",
    "HILSERLPolicy",
    "LayerNormContinuousCritic",
    "MlpPolicy",
    "MultiInputPolicy",
    "soft_actor_loss",
    "soft_td_loss",
    "temperature_loss",
]
