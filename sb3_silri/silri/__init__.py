from sb3_silri.silri.ablations import SiLRIWithoutRL
from sb3_silri.silri.constraints import CONSTRAINTS, LAGRANGE_UPDATES
from sb3_silri.silri.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, SiLRIPolicy
from sb3_silri.silri.presets import SILRI_PRESETS, preset
from sb3_silri.silri.silri import SiLRI

__all__ = [
    "CONSTRAINTS",
    "LAGRANGE_UPDATES",
    "SILRI_PRESETS",
    "CnnPolicy",
    "MlpPolicy",
    "MultiInputPolicy",
    "SiLRI",
    "SiLRIPolicy",
    "SiLRIWithoutRL",
    "preset",
]
