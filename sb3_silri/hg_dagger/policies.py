"""HG-DAgger uses SiLRI's policies unchanged ("identical network architectures"): only its actor and the
optional gripper head are trained."""

from sb3_silri.silri.policies import CnnPolicy, MlpPolicy, MultiInputPolicy, SiLRIPolicy

HGDAggerPolicy = SiLRIPolicy

__all__ = ["CnnPolicy", "HGDAggerPolicy", "MlpPolicy", "MultiInputPolicy"]
