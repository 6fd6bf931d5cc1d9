"""Typed handles on the MuJoCo simulation below a Gymnasium wrapper stack, each checked once where a wrapper is built."""

from typing import Any

import gymnasium as gym


def mujoco_env(env: gym.Env, wrapper: str) -> Any:
    """
    :param env: A MuJoCo env, or any wrapper around one
    :param wrapper: The wrapper that needs it, for the error message
    :return: The unwrapped env, whose ``model`` and ``data`` are the MuJoCo simulation
    :raises ValueError: If the env below the wrappers has no MuJoCo model
    """
    base = env.unwrapped
    if getattr(base, "model", None) is None or getattr(base, "data", None) is None:
        raise ValueError(f"{wrapper} needs a MuJoCo env (model and data), got {type(base).__name__}")
    return base


def fetch_env(env: gym.Env, wrapper: str) -> Any:
    """
    :param env: A gymnasium-robotics Fetch env, or any wrapper around one
    :param wrapper: The wrapper that needs it, for the error message
    :return: The unwrapped Fetch env (``model``, ``data``, ``_utils``, ``goal``)
    :raises ValueError: If the env below the wrappers is not a gymnasium-robotics MuJoCo robot env
    """
    base = mujoco_env(env, wrapper)
    if getattr(base, "_utils", None) is None:
        raise ValueError(f"{wrapper} needs a gymnasium-robotics Fetch env, got {type(base).__name__}")
    return base
