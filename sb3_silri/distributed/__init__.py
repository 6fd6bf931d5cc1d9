"""Asynchronous actor–learner training for real arms: the actor keeps the control loop at its rate while the
learner trains on another process or machine (Ray)."""

from sb3_silri.distributed.actor import LearnerLink, LearnerUnavailable, RobotActor, exploration_action
from sb3_silri.distributed.chunks import TransitionChunk
from sb3_silri.distributed.learner import Learner, SpacesEnv

__all__ = ["Learner", "LearnerLink", "LearnerUnavailable", "RobotActor", "SpacesEnv", "TransitionChunk", "exploration_action"]
