"""HG-DAgger's policy: the shared deterministic actor ("identical network architectures") and the optional gripper
head, the only networks HG-DAgger trains; no critic, β or λ is built."""

from stable_baselines3.common.torch_layers import CombinedExtractor, NatureCNN
from stable_baselines3.common.type_aliases import Schedule

from sb3_silri.common.policies import InterventionTD3Policy, with_features_extractor


class HGDAggerPolicy(InterventionTD3Policy):
    """
    :class:`~sb3_silri.common.policies.InterventionTD3Policy` without the critics and the target actor: the actor and
    the optional discrete gripper head, both fitted to the human's actions.

    :param kwargs: Every argument of :class:`~sb3_silri.common.policies.InterventionTD3Policy` (``n_critics`` unused)
    """

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor(features_extractor=None)
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)
        self._build_gripper()

    def set_training_mode(self, mode: bool) -> None:
        self.actor.set_training_mode(mode)
        if self.gripper is not None:
            self.gripper.set_training_mode(mode)
        self.training = mode


MlpPolicy = HGDAggerPolicy
CnnPolicy = with_features_extractor(HGDAggerPolicy, NatureCNN, "CnnPolicy")
MultiInputPolicy = with_features_extractor(HGDAggerPolicy, CombinedExtractor, "MultiInputPolicy")

__all__ = ["CnnPolicy", "HGDAggerPolicy", "MlpPolicy", "MultiInputPolicy"]
