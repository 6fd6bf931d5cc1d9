"""Helpers around SB3 replay buffers for the two-buffer (online D_R + intervention D_I) scheme."""

import contextlib
import os
import zipfile
import zlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples

Samples = ReplayBufferSamples | DictReplayBufferSamples


@contextlib.contextmanager
def reading_npz(path: str | os.PathLike) -> Iterator[Any]:
    """
    ``np.load`` of a buffer file without pickle, whose damage (a cut-off or garbled file) is one error naming the file.

    :param path: The ``.npz`` file
    :raises ValueError: If the file cannot be read as a whole
    """
    try:
        with open(path, "rb") as file, np.load(file, allow_pickle=False) as data:
            yield data
    except FileNotFoundError:
        raise
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        raise ValueError(
            f"{path} could not be read ({type(error).__name__}: {error}): the file is damaged; restore it from a copy"
        ) from None


def make_intervention_buffer(
    buffer_size: int,
    observation_space: spaces.Space,
    action_space: spaces.Box,
    device: th.device | str,
    frames_from: ReplayBuffer | None = None,
) -> ReplayBuffer:
    """
    Create the intervention buffer D_I. It has one env column whatever the number of training envs, since
    interventions arrive one env at a time, and never uses ``optimize_memory_usage`` (an intervened
    transition's next observation is not the next row's observation).

    :param buffer_size: Capacity in transitions
    :param observation_space: Observation space (Box or Dict; images stay uint8)
    :param action_space: Action space
    :param device: Device the sampled tensors go to
    :param frames_from: D_R; when it stores each camera frame once (``FrameOnceDictReplayBuffer``), D_I's takeovers
        refer to its frames instead of copying them (``FrameSharingInterventionBuffer``)
    :return: A ``ReplayBuffer``, ``DictReplayBuffer`` or ``FrameSharingInterventionBuffer``
    """
    from sb3_silri.common.frame_buffer import FrameOnceDictReplayBuffer, FrameSharingInterventionBuffer

    if isinstance(frames_from, FrameOnceDictReplayBuffer):
        assert isinstance(observation_space, spaces.Dict)
        return FrameSharingInterventionBuffer(buffer_size, observation_space, action_space, frames_from, device=device)
    buffer_class = DictReplayBuffer if isinstance(observation_space, spaces.Dict) else ReplayBuffer
    return buffer_class(
        buffer_size,
        observation_space,
        action_space,
        device=device,
        n_envs=1,
        optimize_memory_usage=False,
        handle_timeout_termination=True,
    )


def select_env_row(obs: np.ndarray | dict[str, np.ndarray], index: int) -> np.ndarray | dict[str, np.ndarray]:
    """
    :param obs: A batch of observations with the env index first (array or dict of arrays)
    :param index: The env to keep
    :return: The same structure with a leading dimension of one
    """
    if isinstance(obs, dict):
        return {key: value[index : index + 1] for key, value in obs.items()}
    return obs[index : index + 1]


def _cat(first: th.Tensor | dict[str, th.Tensor], second: th.Tensor | dict[str, th.Tensor]):
    if isinstance(first, dict):
        assert isinstance(second, dict)
        return {key: th.cat([first[key], second[key]], dim=0) for key in first}
    assert isinstance(second, th.Tensor)
    return th.cat([first, second], dim=0)


def concatenate_samples(first: Samples, second: Samples, gamma: float) -> Samples:
    """
    Concatenate two replay samples along the batch dimension (D_R's batch, then D_I's).

    :param first: Samples from one buffer
    :param second: Samples from the other
    :param gamma: Discount used for a side that carries no per-sample discounts (n-step buffers do)
    :return: One sample of the same type, of the summed batch size
    """
    discounts = None
    if first.discounts is not None or second.discounts is not None:
        discounts = th.cat(
            [part.discounts if part.discounts is not None else th.full_like(part.rewards, gamma) for part in (first, second)]
        )
    # The fields of SB3's plain or dict samples, whichever type the two sides are.
    fields: dict[str, Any] = {
        "observations": _cat(first.observations, second.observations),
        "actions": th.cat([first.actions, second.actions]),
        "next_observations": _cat(first.next_observations, second.next_observations),
        "dones": th.cat([first.dones, second.dones]),
        "rewards": th.cat([first.rewards, second.rewards]),
        "discounts": discounts,
    }
    return type(first)(**fields)


#: Names the format of a saved intervention buffer (numpy arrays and JSON, no pickle).
BUFFER_FORMAT = "sb3-silri intervention buffer, npz v1"


def _chronological(array: np.ndarray, pos: int, full: bool) -> np.ndarray:
    """:return: The filled rows of a ring buffer's array, oldest first"""
    return np.roll(array, -pos, axis=0) if full else array[:pos]


def _space_signature(observation_space: spaces.Space, action_space: spaces.Box) -> dict[str, Any]:
    """What a buffer's rows depend on: each observation key's shape and dtype, the action's shape and bounds."""
    boxes = observation_space.spaces if isinstance(observation_space, spaces.Dict) else {"": observation_space}
    return {
        "observations": {key: [list(space.shape), str(space.dtype)] for key, space in boxes.items()},
        "action_shape": list(action_space.shape),
        "action_low": np.asarray(action_space.low, dtype=float).tolist(),
        "action_high": np.asarray(action_space.high, dtype=float).tolist(),
    }


def writes_as_npz(buffer: ReplayBuffer) -> bool:
    """
    :param buffer: A replay buffer
    :return: Whether :func:`save_buffer_npz` can write it: SB3's plain or dict buffer with its next observations
        stored, or a buffer that writes what else it holds (``npz_extras``, as the frame-once buffer does); a HER
        buffer keeps episode bookkeeping these arrays do not hold
    """
    writes_itself = callable(getattr(buffer, "npz_extras", None)) or callable(getattr(buffer, "frames_in_order", None))
    known = type(buffer) in (ReplayBuffer, DictReplayBuffer) or writes_itself
    return known and not buffer.optimize_memory_usage


def save_buffer_npz(buffer: ReplayBuffer, path: str, row_columns: dict[str, np.ndarray] | None = None) -> None:
    """
    Write a replay buffer (D_I, or D_R in a checkpoint) as numpy arrays and a JSON header, without pickle: reading it
    back cannot run code. Only the filled rows are written, oldest first, so the file grows with the data, not with
    the buffer's capacity.

    :param buffer: A ``ReplayBuffer`` or ``DictReplayBuffer`` that stores next observations
        (``optimize_memory_usage=False``; see :func:`writes_as_npz`)
    :param path: The ``.npz`` file
    :param row_columns: Per-row columns kept beside the buffer (ConRFT's Monte-Carlo returns of D_I), filled rows
        oldest first; :func:`read_row_columns` reads them back
    """
    if not writes_as_npz(buffer):
        raise TypeError(
            f"{type(buffer).__name__} (optimize_memory_usage={getattr(buffer, 'optimize_memory_usage', None)}) cannot be "
            f"written as .npz: save it with the algorithm's save_replay_buffer"
        )
    import json

    pos, full = buffer.pos, buffer.full
    arrays: dict[str, np.ndarray] = {}
    for prefix, values in (("obs", buffer.observations), ("next_obs", buffer.next_observations)):
        parts = values.items() if isinstance(values, dict) else [("", values)]
        for key, array in parts:
            arrays[f"{prefix}/{key}"] = _chronological(array, pos, full)
    for name in ("actions", "rewards", "dones", "timeouts"):
        arrays[name] = _chronological(getattr(buffer, name), pos, full)
    extras = getattr(buffer, "npz_extras", None)
    if extras is not None:
        arrays.update({f"extra/{name}": array for name, array in extras().items()})
    frames_in_order = getattr(buffer, "frames_in_order", None)
    if frames_in_order is not None:
        # Frames this buffer shares or refers to, written out in the plain buffer's layout.
        arrays.update(frames_in_order())
    for name, column in (row_columns or {}).items():
        if len(column) != buffer.size():
            raise ValueError(f"the per-row column {name!r} has {len(column)} rows, the buffer {buffer.size()}")
        arrays[f"row/{name}"] = column
    header = {
        "format": BUFFER_FORMAT,
        "size": buffer.size(),
        "n_envs": buffer.n_envs,
        "buffer_class": type(buffer).__name__,
        **_space_signature(buffer.observation_space, buffer.action_space),
    }
    arrays["header"] = np.array(json.dumps(header))
    with open(path, "wb") as file:
        np.savez(file, **arrays)


def read_buffer_npz(
    path: str, buffer: ReplayBuffer, name: str = "intervention buffer", capacity_argument: str = "intervention_buffer_size"
) -> None:
    """
    Fill ``buffer`` (emptied first) from a file written by :func:`save_buffer_npz`, after checking that it was
    recorded in the same spaces, with as many env columns, and fits.

    :param path: The ``.npz`` file
    :param buffer: The buffer to fill (its capacity and device stay)
    :param name: What the buffer is, for the error messages
    :param capacity_argument: The constructor argument that sets the buffer's capacity, for the error messages
    :raises ValueError: If the file is not such a buffer, its spaces or env columns differ, or it holds more rows
        than the buffer takes
    """
    import json

    with reading_npz(path) as data:
        if "header" not in data.files:
            raise ValueError(f"{path} is not a buffer written by this package (no header)")
        header = json.loads(str(data["header"]))
        if header.get("format") != BUFFER_FORMAT:
            raise ValueError(f"{path} is in format {header.get('format')!r}, expected {BUFFER_FORMAT!r}")
        expected = _space_signature(buffer.observation_space, buffer.action_space)
        recorded = {key: header[key] for key in expected}
        if recorded != expected:
            raise ValueError(
                f"the {name} in {path} was recorded with observation space {recorded['observations']} "
                f"and action shape {recorded['action_shape']} in [{recorded['action_low']}, {recorded['action_high']}], "
                f"but the model has {expected['observations']} and {expected['action_shape']} in "
                f"[{expected['action_low']}, {expected['action_high']}]: load it into a model built for the same env"
            )
        # Files written before the header recorded it are D_I's, which always has one env column.
        n_envs = int(header.get("n_envs", 1))
        if n_envs != buffer.n_envs:
            raise ValueError(
                f"the {name} in {path} has {n_envs} env columns, the model's has {buffer.n_envs}: use {n_envs} envs"
            )
        if hasattr(buffer, "npz_extras") != any(file.startswith("extra/") for file in data.files):
            # Files written before the header named the class are SB3's plain or dict buffers.
            written_by = header.get("buffer_class", "a plain or dict buffer")
            raise ValueError(
                f"the {name} in {path} was written by {written_by}, the model's is a {type(buffer).__name__}: "
                f"build the model with the same replay_buffer_class"
            )
        size = int(header["size"])
        if size > buffer.buffer_size:
            raise ValueError(
                f"{path} holds {size} transitions but the model's {name} takes {buffer.buffer_size}: "
                f"build the model with {capacity_argument} >= {size}"
            )
        buffer.reset()
        for prefix, target in (("obs", buffer.observations), ("next_obs", buffer.next_observations)):
            if isinstance(target, dict):
                for key in target:
                    target[key][:size] = data[f"{prefix}/{key}"]
            else:
                target[:size] = data[f"{prefix}/"]
        for field in ("actions", "rewards", "dones", "timeouts"):
            getattr(buffer, field)[:size] = data[field]
        if hasattr(buffer, "restore_frames"):
            buffer.restore_frames(data, size)
        if hasattr(buffer, "restore_npz_extras"):
            buffer.restore_npz_extras({name[len("extra/") :]: data[name] for name in data.files if name.startswith("extra/")})
    buffer.pos = size % buffer.buffer_size
    buffer.full = size == buffer.buffer_size


def read_row_columns(path: str) -> dict[str, np.ndarray]:
    """
    :param path: A ``.npz`` file written by :func:`save_buffer_npz`
    :return: The per-row columns it holds beside the buffer's rows (none for files written without them)
    """
    with reading_npz(path) as data:
        return {name[len("row/") :]: data[name] for name in data.files if name.startswith("row/")}


def load_buffer_npz(
    path: str,
    observation_space: spaces.Space,
    action_space: spaces.Box,
    capacity: int,
    device: th.device | str,
    frames_from: ReplayBuffer | None = None,
) -> ReplayBuffer:
    """
    Read an intervention buffer written by :func:`save_buffer_npz` into a new buffer of ``capacity`` rows.

    :param path: The ``.npz`` file
    :param observation_space: The model's observation space
    :param action_space: The model's action space
    :param capacity: The new buffer's capacity
    :param device: Device of the sampled tensors
    :param frames_from: D_R, as for :func:`make_intervention_buffer`
    :return: The buffer
    :raises ValueError: As :func:`read_buffer_npz`
    """
    buffer = make_intervention_buffer(capacity, observation_space, action_space, device, frames_from)
    read_buffer_npz(path, buffer)
    return buffer
