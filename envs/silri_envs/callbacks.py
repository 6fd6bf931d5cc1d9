"""Training callbacks that need the human-in-the-loop env layer (the algorithm package does not import it)."""

from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback

from silri_envs.copilots.simulated import SimulatedCopilot
from silri_envs.gym_hil_tasks import GYM_HIL_TASKS, make_gym_hil_task
from silri_envs.record import record_demonstrations


class InitialDemonstrations(BaseCallback):
    """
    Before the first step, record ``n_episodes`` successful episodes of the training task driven by a
    simulated human (gating "always") and add them to the model's intervention buffer: the paper's
    "20 initial demonstrations", for a run started from the command line. Nothing is recorded when D_I
    already holds demonstrations (a resumed run, or a ``demonstrations`` dataset given to the model).

    :param n_episodes: Successful episodes to record (paper: 20)
    :param profile: Simulated human profile; None takes the training env's ``copilot_profile``
    :param seed: Seed of the human and of the first reset
    :param verbose: Verbosity
    """

    def __init__(self, n_episodes: int = 20, profile: str | None = None, seed: int = 0, verbose: int = 0):
        super().__init__(verbose)
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
        self.n_episodes = n_episodes
        self.profile = profile
        self.seed = seed

    def _on_training_start(self) -> None:
        model: Any = self.model
        if not hasattr(model, "add_demonstrations"):
            raise TypeError(f"{type(model).__name__} has no intervention buffer to put demonstrations in")
        if model.n_demonstration_transitions > 0:
            return
        spec = self.training_env.get_attr("spec")[0]
        kwargs = dict(spec.kwargs) if spec is not None else {}
        env_id = getattr(spec, "id", None)
        gym_hil_task = {env: task for task, env in GYM_HIL_TASKS.items()}.get(env_id)
        task = kwargs.get("task") or gym_hil_task
        if task is None:
            raise ValueError(
                f"InitialDemonstrations needs a silri_envs task or a gym-hil task of silri_envs.gym_hil_tasks, got env id "
                f"{env_id!r}: record demonstrations yourself and pass them with `demonstrations: <dataset id>`"
            )
        profile = self.profile or kwargs.get("copilot_profile") or "unskilled"
        copilot = SimulatedCopilot(task, profile, "always", seed=self.seed)
        if gym_hil_task is not None:
            demo_env = make_gym_hil_task(gym_hil_task, copilot=copilot)
        else:
            kwargs.update(copilot=copilot, copilot_profile=profile)
            demo_env = gym.make(env_id, **{k: v for k, v in kwargs.items() if k != "task"})
        episodes = record_demonstrations(demo_env, n_episodes=self.n_episodes, seed=self.seed)
        demo_env.close()
        n_added = model.add_demonstrations(episodes)
        if self.verbose:
            print(f"recorded {self.n_episodes} {profile} demonstrations ({n_added} transitions) into D_I")

    def _on_step(self) -> bool:
        return True
