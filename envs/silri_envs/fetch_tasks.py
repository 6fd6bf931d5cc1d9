"""Registered human-in-the-loop tasks: a Fetch env composed with the wrappers of this package."""

from typing import Any

import gymnasium as gym

from silri_envs.copilots.base import Copilot
from silri_envs.copilots.simulated import SimulatedCopilot
from silri_envs.wrappers.disturbance import ObjectDisturbance
from silri_envs.wrappers.intervention import InterventionWrapper
from silri_envs.wrappers.observations import CameraObservation
from silri_envs.wrappers.rewards import SparseRewardWrapper
from silri_envs.wrappers.workspace import WorkspaceClip

TASKS = ("FetchReach", "FetchPush", "FetchPickAndPlace")
#: The translational workspace of every Fetch task: the table top in front of the robot and 50 cm above it
#: (FetchPickAndPlace puts goals up to 45 cm above the table).
FETCH_WORKSPACE = ((1.05, 0.40, 0.41), (1.55, 1.10, 0.90))
OBSERVATION_MODES = ("state", "image", "features")
REWARD_MODES = ("sparse", "env", "classifier")


def make_task(
    task: str,
    copilot_profile: str | None = "unskilled",
    gating: str = "sop",
    observation_mode: str = "state",
    reward_mode: str = "sparse",
    disturbance: bool = False,
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = FETCH_WORKSPACE,
    image_size: int = 84,
    cameras: dict[str, Any] | None = None,
    copilot: Copilot | None = None,
    copilot_seed: int | None = None,
    reward_classifier: Any = None,
    reward_classifier_kwargs: dict[str, Any] | None = None,
    time_limit: int | None = None,
    render_mode: str | None = None,
    object_range: float | None = None,
    target_range: float | None = None,
    backbone_kwargs: dict[str, Any] | None = None,
) -> gym.Env:
    """
    Build a human-in-the-loop Fetch task (innermost first): the gymnasium-robotics env with its time limit,
    the object disturbance, the workspace clip, camera observations, the reward, and the copilot's takeovers.

    :param task: "FetchReach", "FetchPush" or "FetchPickAndPlace"
    :param copilot_profile: "skilled", "unskilled" or "noiseless" simulated human; None for no copilot
    :param gating: When the simulated human takes over: "sop", "always" or "distance"
    :param observation_mode: "state" (the Fetch dict), "image" (plus side and wrist cameras) or "features" (the
        cameras as a frozen backbone's feature maps, ``BackboneFeatures``; train with ``CachedFeaturesExtractor``)
    :param reward_mode: "sparse" (+10 on success, which ends the episode, -0.05 per step), "env" (Fetch's
        own -1/0 reward) or "classifier" (a learned success classifier on the camera images; needs
        ``observation_mode="image"`` and ``reward_classifier``)
    :param disturbance: Move the object once per episode (the paper's robustness study)
    :param workspace: (low, high) corners of the box the gripper target is clipped to, or None
    :param image_size: Height and width of the camera images
    :param cameras: Observation key → camera (see ``CameraObservation``); None for the side and wrist cameras
    :param copilot: A copilot (a teleop device, say) that replaces the simulated human
    :param copilot_seed: Seed of the simulated human
    :param reward_classifier: A ``SuccessClassifier`` for ``reward_mode="classifier"``
    :param reward_classifier_kwargs: Keyword arguments of ``ClassifierReward`` (label buffer, corrections)
    :param time_limit: Time limit in steps, applied inside the copilot's wrapper so that it sees every episode end;
        the gymnasium-robotics default (50) when None. Not ``max_episode_steps``: ``gym.make`` takes that argument
        itself and puts its TimeLimit outside every wrapper here
    :param render_mode: Passed to the Fetch env
    :param object_range: Half-width (m) of the square the block starts in, at least 0.1; None keeps Fetch's
        0.15. The paper's real tasks reset the scene to nearly the same state, far narrower than Fetch's
    :param target_range: Half-width (m) of the goal's sampling box; None keeps Fetch's default
    :param backbone_kwargs: Keyword arguments of ``BackboneFeatures`` (backbone, weights file, dtype) for
        ``observation_mode="features"``
    :return: The composed env
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known tasks: {list(TASKS)}")
    if observation_mode not in OBSERVATION_MODES:
        raise ValueError(f"unknown observation_mode {observation_mode!r}; use one of {list(OBSERVATION_MODES)}")
    if reward_mode not in REWARD_MODES:
        raise ValueError(f"unknown reward_mode {reward_mode!r}; use one of {list(REWARD_MODES)}")
    if reward_mode == "classifier" and (observation_mode == "state" or reward_classifier is None):
        raise ValueError("reward_mode='classifier' needs camera images (observation_mode='image') and a reward_classifier")
    if backbone_kwargs is not None and observation_mode != "features":
        raise ValueError("backbone_kwargs configure observation_mode='features' only")
    kwargs: dict[str, Any] = {"render_mode": render_mode}
    if time_limit is not None:
        kwargs["max_episode_steps"] = time_limit
    if object_range is not None and object_range < 0.1:
        # Fetch redraws the block's start until it is 10 cm from the gripper: a narrower square never ends.
        raise ValueError(
            f"object_range must be at least 0.1 m (Fetch keeps the block 10 cm from the gripper), got {object_range}"
        )
    env = gym.make(f"{task}-v4", **kwargs)
    for attribute, value in (("obj_range", object_range), ("target_range", target_range)):
        if value is not None:
            setattr(env.unwrapped, attribute, float(value))
    if disturbance:
        env = ObjectDisturbance(env, seed=copilot_seed)
    if workspace is not None:
        env = WorkspaceClip(env, *workspace)
    if observation_mode in ("image", "features"):
        env = CameraObservation(env, cameras=cameras, size=image_size)
    if reward_mode == "sparse":
        env = SparseRewardWrapper(env)
    elif reward_mode == "classifier":
        from silri_envs.wrappers.classifier_reward import ClassifierReward

        env = ClassifierReward(env, reward_classifier, **(reward_classifier_kwargs or {}))
    if observation_mode == "features":
        from silri_envs.wrappers.backbone_features import BackboneFeatures

        # After the reward (a success classifier sees the frames), before the copilot (a person sees the arm).
        env = BackboneFeatures(env, **(backbone_kwargs or {}))
    if copilot is None and copilot_profile is not None:
        copilot = SimulatedCopilot(task, copilot_profile, gating, seed=copilot_seed)
    if copilot is not None:
        env = InterventionWrapper(env, copilot)
    return env


def register_tasks() -> None:
    """Register ``silri/<Task>-v0`` (state), ``silri/<Task>Image-v0`` and ``silri/<Task>Features-v0`` for every Fetch
    task."""
    for task in TASKS:
        for suffix, mode in (("", "state"), ("Image", "image"), ("Features", "features")):
            env_id = f"silri/{task}{suffix}-v0"
            if env_id not in gym.registry:
                gym.register(
                    env_id,
                    entry_point="silri_envs.fetch_tasks:make_task",
                    kwargs={"task": task, "observation_mode": mode},
                    disable_env_checker=True,
                )
