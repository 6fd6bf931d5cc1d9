from sb3_silri.hg_dagger.hg_dagger import HGDAgger, behavior_cloning_loss
from sb3_silri.hg_dagger.policies import CnnPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["CnnPolicy", "HGDAgger", "MlpPolicy", "MultiInputPolicy", "behavior_cloning_loss"]
