"""silri_envs: the human-in-the-loop Gymnasium layer of sb3-silri (copilots, wrappers, experts, tasks)."""

import gymnasium as gym
import gymnasium_robotics

from silri_envs.fetch_tasks import make_task, register_tasks
from silri_envs.gym_hil_tasks import register_gym_hil_tasks
from silri_envs.robots.arm_tasks import register_arm_tasks

# The Fetch ids (FetchReach-v4, ...) live in gymnasium-robotics; registering them here means importing
# silri_envs is enough to make them, and ours (silri/FetchPush-v0, ...).
gym.register_envs(gymnasium_robotics)
register_tasks()
register_arm_tasks()
# gym-hil's Panda tasks (silri/PandaPickCube-v0, and gym-hil's own gym_hil/ ids) when the gym-hil extra is installed.
register_gym_hil_tasks()

__all__ = ["make_task", "register_tasks"]
