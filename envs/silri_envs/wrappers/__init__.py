from silri_envs.wrappers.intervention import EPISODE_STATS, INTERVENE_ACTION, INTERVENED, InterventionWrapper
from silri_envs.wrappers.rewards import SparseRewardWrapper

__all__ = ["EPISODE_STATS", "INTERVENED", "INTERVENE_ACTION", "InterventionWrapper", "SparseRewardWrapper"]
