"""silri_envs: the human-in-the-loop Gymnasium layer of sb3-silri (copilots, wrappers, experts, tasks)."""

import gymnasium as gym
import gymnasium_robotics

# The Fetch ids (FetchReach-v4, ...) live in gymnasium-robotics; registering them here means importing
# silri_envs is enough to make them.
gym.register_envs(gymnasium_robotics)
