from sb3_silri.common.losses import behavior_cloning_loss
from sb3_silri.hg_dagger.hg_dagger import HGDAgger
from sb3_silri.hg_dagger.policies import CnnPolicy, HGDAggerPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["CnnPolicy", "HGDAgger", "HGDAggerPolicy", "MlpPolicy", "MultiInputPolicy", "behavior_cloning_loss"]
