"""Deterministic evaluation of a policy on a task, without any copilot."""

from typing import Any

import gymnasium as gym
import numpy as np


def success_rate(model: Any, env: gym.Env, n_episodes: int, seed: int) -> float:
    """
    Fraction of episodes that end in success (``info["is_success"]`` of the last step) under the model's
    deterministic actions; episode ``k`` is reset with ``seed + k`` so that every call sees the same tasks.

    :param model: Anything with SB3's ``predict(obs, deterministic=True)``
    :param env: The evaluation env (no copilot in it: every step is the policy's)
    :param n_episodes: Episodes to run
    :param seed: Seed of the first episode
    :return: The success rate
    """
    successes = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, info = False, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(bool(info.get("is_success", False)))
    return float(np.mean(successes))
