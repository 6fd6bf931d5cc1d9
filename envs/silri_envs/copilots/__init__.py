from silri_envs.copilots.base import Copilot

__all__ = ["Copilot"]
