from sb3_silri.silri.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, SiLRIPolicy
from sb3_silri.silri.silri import SILRI_PRESETS, SiLRI

__all__ = ["SILRI_PRESETS", "CnnPolicy", "MlpPolicy", "MultiInputPolicy", "SiLRI", "SiLRIPolicy"]
