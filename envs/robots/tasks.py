"""Registered real-arm tasks: a Franka or UR env with its time limit, a success-classifier reward and the
person's teleop device as copilot."""

from typing import Any

import gymnasium as gym

ROBOTS = ("franka", "ur")


def make_arm_task(
    robot: str = "franka",
    copilot_device: str | None = "spacemouse",
    copilot_kwargs: dict[str, Any] | None = None,
    reward_classifier: str | None = None,
    max_episode_steps: int = 100,
    **robot_kwargs: Any,
) -> gym.Env:
    """
    :param robot: "franka" (franky) or "ur" (ur_rtde)
    :param copilot_device: "spacemouse", "keyboard" or "gamepad" for a person, None for no copilot
    :param copilot_kwargs: Keyword arguments of the device (engage button, speeds, ...)
    :param reward_classifier: Path of a trained ``SuccessClassifier`` (``python -m silri_envs.classifier``);
        None leaves the reward at 0 (demonstration recording, tests)
    :param max_episode_steps: Time limit (paper: 90-200 steps at 10 Hz)
    :param robot_kwargs: Keyword arguments of the robot env (hostname, workspace, cameras, control_hz, ...)
    :return: The composed env
    """
    if robot == "franka":
        from silri_envs.robots.franka import FrankaEnv

        env: gym.Env = FrankaEnv(**robot_kwargs)
    elif robot == "ur":
        from silri_envs.robots.ur import UREnv

        env = UREnv(**robot_kwargs)
    else:
        raise ValueError(f"unknown robot {robot!r}; known robots: {list(ROBOTS)}")
    env = gym.wrappers.TimeLimit(env, max_episode_steps)
    if reward_classifier is not None:
        from silri_envs.classifier import SuccessClassifier
        from silri_envs.wrappers.classifier_reward import ClassifierReward

        env = ClassifierReward(env, SuccessClassifier.load(reward_classifier))
    if copilot_device is not None:
        from silri_envs.copilots.teleop import make_teleop_copilot
        from silri_envs.wrappers.intervention import InterventionWrapper

        copilot = make_teleop_copilot(copilot_device, action_dim=7, **(copilot_kwargs or {}))
        env = InterventionWrapper(env, copilot)
    return env


def register_arm_tasks() -> None:
    """Register ``silri/Franka-v0`` and ``silri/UR-v0`` (no hardware is touched until an env is made)."""
    for robot, env_id in (("franka", "silri/Franka-v0"), ("ur", "silri/UR-v0")):
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="silri_envs.robots.tasks:make_arm_task", kwargs={"robot": robot})
