from sb3_silri.silri.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, SiLRIPolicy
from sb3_silri.silri.silri import SiLRI

__all__ = ["CnnPolicy", "MlpPolicy", "MultiInputPolicy", "SiLRI", "SiLRIPolicy"]
