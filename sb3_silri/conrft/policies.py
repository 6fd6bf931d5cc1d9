"""ConRFT's policy: the shared deterministic actor, twin critics and optional gripper head
(:class:`~sb3_silri.common.policies.InterventionTD3Policy`), the networks ConRFT trains; its consistency-policy head
is not built (see :class:`~sb3_silri.conrft.ConRFT`)."""

from sb3_silri.common.policies import CnnPolicy, InterventionTD3Policy, MlpPolicy, MultiInputPolicy

ConRFTPolicy = InterventionTD3Policy

__all__ = ["CnnPolicy", "ConRFTPolicy", "MlpPolicy", "MultiInputPolicy"]
