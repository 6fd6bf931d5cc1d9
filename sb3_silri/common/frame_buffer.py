"""A dict replay buffer that stores each camera frame once (issue 17).

SB3's ``DictReplayBuffer`` keeps every key twice per transition, as observation and as next observation. A frame is
the next observation of one step and the observation of the step after it, so for image keys that doubles the
memory: 2 × 128×128 cameras and 200,000 transitions are ~40 GB. Here an image key is stored once per step, and a
step's next frame is read from the next row of the same env column. Two kinds of step are the exception, and they
are handled:

- the step that ends an episode (termination or time-limit truncation), whose next observation is the terminal one
  while the next row starts a new episode: its next frame is kept aside until the row is overwritten;
- the newest step of each env, whose next row is not written yet: its next frame is held until the next ``add``.

Proprioception and other non-image keys are small and stored as SB3 stores them. Sampling returns exactly what
``DictReplayBuffer`` returns for the same rows (tested over random episode boundaries, truncations, several envs and
wrap-around).
"""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_silri.common.vision import image_keys


class FrameOnceDictReplayBuffer(DictReplayBuffer):
    """
    ``DictReplayBuffer`` with each image key's frames stored once (see the module docstring). For
    ``replay_buffer_class=FrameOnceDictReplayBuffer``; every argument as SB3's.

    :param buffer_size: Capacity (transitions, over all envs)
    :param observation_space: A Dict space with at least one image key
    :param action_space: The action space
    :param device: Device of the sampled tensors
    :param n_envs: Parallel envs
    :param optimize_memory_usage: Must be False (SB3's dict buffer has no such mode; this class is the memory saving)
    :param handle_timeout_termination: As SB3's
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ):
        self.frame_keys = image_keys(observation_space)
        if not self.frame_keys:
            raise ValueError("FrameOnceDictReplayBuffer saves memory on camera images; these observations have none")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        for key in self.frame_keys:
            # Allocated by SB3 (lazily: the pages were never touched), never used here.
            del self.next_observations[key]
        # (row, env) → the terminal frame of a step that ended its episode; and the newest step's next frame per env.
        self.terminal_frames: dict[tuple[int, int], dict[str, np.ndarray]] = {}
        self.pending_frames: dict[str, np.ndarray] = {
            key: np.zeros((self.n_envs, *self.obs_shape[key]), dtype=observation_space[key].dtype) for key in self.frame_keys
        }

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        row = self.pos
        for env in range(self.n_envs):
            # The row is being overwritten: a terminal frame kept for its old step goes with it.
            self.terminal_frames.pop((row, env), None)
        frames = {key: next_obs[key] for key in self.frame_keys}
        state_next = {key: value for key, value in next_obs.items() if key not in self.frame_keys}
        super().add(obs, state_next, action, reward, done, infos)
        for env in np.flatnonzero(np.asarray(done).reshape(-1)):
            # The next row of this env starts a new episode: keep this step's own (terminal) next frame.
            self.terminal_frames[(row, int(env))] = {key: np.array(frames[key][env]) for key in self.frame_keys}
        for key in self.frame_keys:
            self.pending_frames[key][:] = np.asarray(frames[key]).reshape(self.pending_frames[key].shape)

    def _next_frames(self, batch_inds: np.ndarray, env_indices: np.ndarray) -> dict[str, np.ndarray]:
        newest = (self.pos - 1) % self.buffer_size
        following = (batch_inds + 1) % self.buffer_size
        frames = {key: self.observations[key][following, env_indices] for key in self.frame_keys}
        for index, (row, env) in enumerate(zip(batch_inds.tolist(), env_indices.tolist(), strict=True)):
            terminal = self.terminal_frames.get((row, env))
            if terminal is not None:
                for key in self.frame_keys:
                    frames[key][index] = terminal[key]
            elif row == newest:
                for key in self.frame_keys:
                    frames[key][index] = self.pending_frames[key][env]
        return frames

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        obs_ = self._normalize_obs({key: obs[batch_inds, env_indices, :] for key, obs in self.observations.items()}, env)
        next_raw = {key: obs[batch_inds, env_indices, :] for key, obs in self.next_observations.items()}
        next_raw.update(self._next_frames(batch_inds, env_indices))
        next_obs_ = self._normalize_obs({key: next_raw[key] for key in self.observations}, env)
        assert isinstance(obs_, dict) and isinstance(next_obs_, dict)
        return DictReplayBufferSamples(
            observations={key: self.to_torch(obs) for key, obs in obs_.items()},
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations={key: self.to_torch(obs) for key, obs in next_obs_.items()},
            dones=self.to_torch(self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(
                -1, 1
            ),
            rewards=self.to_torch(self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)),
        )

    def npz_extras(self) -> dict[str, np.ndarray]:
        """
        :return: What :func:`sb3_silri.common.buffers.save_buffer_npz` writes besides SB3's arrays: the kept terminal
            frames (their rows renumbered oldest first, as the file's rows are) and each env's pending next frame
        """
        kept = sorted(self.terminal_frames)
        rows = np.array([(row - self.pos) % self.buffer_size if self.full else row for row, _ in kept], dtype=np.int64)
        arrays = {"terminal/rows": rows, "terminal/envs": np.array([env for _, env in kept], dtype=np.int64)}
        for key in self.frame_keys:
            shape = (0, *self.obs_shape[key])
            frames = [self.terminal_frames[place][key] for place in kept]
            arrays[f"terminal/{key}"] = np.stack(frames) if frames else np.zeros(shape, self.observations[key].dtype)
            arrays[f"pending/{key}"] = self.pending_frames[key]
        return arrays

    def restore_npz_extras(self, data: Any) -> None:
        """
        :param data: An open ``.npz`` written from a buffer of this class (rows oldest first, from row 0)
        """
        self.terminal_frames = {
            (int(row), int(env)): {key: np.array(data[f"terminal/{key}"][index]) for key in self.frame_keys}
            for index, (row, env) in enumerate(zip(data["terminal/rows"], data["terminal/envs"], strict=True))
        }
        for key in self.frame_keys:
            self.pending_frames[key][:] = data[f"pending/{key}"]

    def nbytes(self) -> int:
        """:return: The bytes this buffer's arrays hold at capacity (frames kept aside not counted: one per episode)"""
        arrays = [*self.observations.values(), *self.next_observations.values(), self.actions, self.rewards, self.dones]
        return int(sum(array.nbytes for array in arrays) + self.timeouts.nbytes)
