"""Bytes per stored transition of D_R with camera observations: SB3's DictReplayBuffer (every key as observation and
as next observation) against FrameOnceDictReplayBuffer (each frame once), and the largest D_R that fits in 16 GiB.

    python benchmarks/frame_buffer_bytes.py --output benchmarks/results/frame_buffer_bytes.json
"""

import argparse
import json
import math
import pathlib

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer

import silri_envs  # noqa: F401
from sb3_silri.common.frame_buffer import FrameOnceDictReplayBuffer

GIB = 2**30
ROWS = 1_000


def per_transition(buffer: DictReplayBuffer) -> float:
    arrays = [*buffer.observations.values(), *buffer.next_observations.values(), buffer.actions, buffer.rewards]
    arrays += [buffer.dones, buffer.timeouts]
    return sum(array.nbytes for array in arrays) / buffer.buffer_size


def measure(name: str, observation_space: spaces.Dict, action_space: spaces.Box) -> dict:
    observation_bytes = sum(math.prod(space.shape) * np.dtype(space.dtype).itemsize for space in observation_space.values())
    plain = per_transition(DictReplayBuffer(ROWS, observation_space, action_space, "cpu"))
    once = per_transition(FrameOnceDictReplayBuffer(ROWS, observation_space, action_space, "cpu"))
    result = {
        "observation": name,
        "bytes_per_observation": observation_bytes,
        "dict_replay_buffer": {"bytes_per_transition": plain, "per_observation": plain / observation_bytes},
        "frame_once": {"bytes_per_transition": once, "per_observation": once / observation_bytes},
        "largest_in_16_gib": {"dict_replay_buffer": int(16 * GIB // plain), "frame_once": int(16 * GIB // once)},
    }
    print(
        f"{name}: one observation {observation_bytes:,} B; DictReplayBuffer {plain:,.0f} B/transition "
        f"({plain / observation_bytes:.3f}×), frame-once {once:,.0f} B ({once / observation_bytes:.3f}×); "
        f"in 16 GiB: {result['largest_in_16_gib']['dict_replay_buffer']:,} → {result['largest_in_16_gib']['frame_once']:,}"
    )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    env = gym.make("silri/FetchReachImage-v0", copilot_profile=None)
    hil_serl_cameras = spaces.Dict(
        {
            "front": spaces.Box(0, 255, (3, 128, 128), dtype=np.uint8),
            "wrist": spaces.Box(0, 255, (3, 128, 128), dtype=np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (19,), dtype=np.float32),
        }
    )
    results = [
        measure("silri/FetchReachImage-v0 (2 × 3×84×84 + state)", env.observation_space, env.action_space),
        measure("HIL-SERL's 2 × 3×128×128 + 19 proprioception", hil_serl_cameras, spaces.Box(-1, 1, (7,), np.float32)),
    ]
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
