"""LeRobotDatasets (format v3.0) read into this package's buffers (:mod:`silri_envs.lerobot_writer` writes them).

A LeRobotDataset is parquet, JSON and mp4 (``meta/info.json``, ``meta/episodes/``, ``meta/tasks.parquet``,
``meta/stats.json``, ``data/chunk-*/file-*.parquet``, ``videos/<camera>/chunk-*/file-*.mp4``): this module reads and
writes it with pyarrow and PyAV (``pip install "sb3-silri[lerobot]"``) and never imports ``lerobot``, whose torch pin
cannot share a venv with this package. Each frame holds the observation before the frame's action, the action, and
``next.reward`` / ``next.done``; LeRobot stores no observation after an episode's last action, so, as LeRobot's own
conversion to transitions does, the last frame's next observation is its own observation (its target does not
bootstrap when the episode terminated). A human-in-the-loop log flags takeovers in
``complementary_info.is_intervention``, as LeRobot's ``ReplayBuffer.to_lerobot_dataset`` writes it.
"""

import json
import os
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from silri_envs.demonstrations import DemonstrationError, Episode, validate_episode
from silri_envs.lerobot_format import (
    CODEBASE_VERSION,
    LeRobotKeys,
    is_camera,
    map_observation_features,
    observation_subspaces,
    require_module,
)


@dataclass
class LeRobotEpisode(Episode):
    """
    An :class:`~silri_envs.demonstrations.Episode` read from a LeRobotDataset.

    :param intervened: Per step, whether the person executed the action (None when the dataset has no such flag:
        every step is the person's, a recording of demonstrations)
    :param episode_index: The episode's ``episode_index`` in the dataset
    """

    intervened: np.ndarray | None = None
    episode_index: int = 0


def read_info(root: pathlib.Path) -> dict[str, Any]:
    """
    :param root: A LeRobotDataset's folder
    :return: Its ``meta/info.json``
    :raises DemonstrationError: If the folder is no LeRobotDataset, or one of a format version this module cannot read
    """
    path = root / "meta" / "info.json"
    if not path.is_file():
        what = "does not exist" if not root.exists() else "has no meta/info.json"
        raise DemonstrationError(f"{root} {what}: give the folder of a LeRobotDataset (the one holding meta/ and data/)")
    try:
        info = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DemonstrationError(
            f"{path} could not be read ({error}): the dataset is damaged; restore it from a copy"
        ) from None
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise DemonstrationError(
            f"{root} is a LeRobotDataset {version}, and this reader reads {CODEBASE_VERSION}: convert it with LeRobot's "
            "python -m lerobot.datasets.v30.convert_dataset_v21_to_v30"
        )
    return info


def _read_parquet_folder(folder: pathlib.Path, columns: list[str] | None = None) -> Any:
    pq = require_module("pyarrow.parquet")
    pa = require_module("pyarrow")
    paths = sorted(folder.glob("*/*.parquet"))
    if not paths:
        raise DemonstrationError(f"{folder} holds no parquet file: the dataset is incomplete; restore it from a copy")
    try:
        return pa.concat_tables([pq.read_table(path, columns=columns) for path in paths])
    except (OSError, pa.ArrowException) as error:
        raise DemonstrationError(
            f"{folder} could not be read ({type(error).__name__}: {error}): restore it from a copy"
        ) from None


def _column(table: Any, name: str) -> np.ndarray:
    """:return: A column as an array, list-valued cells as rows"""
    pa = require_module("pyarrow")
    column = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(column.type):
        return column.flatten().to_numpy(zero_copy_only=False).reshape(len(column), column.type.list_size)
    if pa.types.is_list(column.type) or pa.types.is_large_list(column.type):
        return np.asarray(column.to_pylist(), dtype=np.float64)
    return column.to_numpy(zero_copy_only=False)


def _decode_png(data: bytes) -> np.ndarray:
    import cv2

    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise DemonstrationError("an image of the dataset could not be decoded: the dataset is damaged")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def decode_video(path: pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    """
    :param path: An mp4 file
    :return: Each frame's presentation time in seconds, and the frames as (N, H, W, 3) uint8 RGB
    """
    av = require_module("av")
    if not path.is_file():
        raise DemonstrationError(f"the video {path} is missing: the dataset is incomplete; restore it from a copy")
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            decoded = [(float(frame.time), frame.to_ndarray(format="rgb24")) for frame in container.decode(stream)]
    except (av.FFmpegError, IndexError) as error:
        raise DemonstrationError(f"the video {path} could not be decoded ({error}): restore it from a copy") from None
    if not decoded:
        raise DemonstrationError(f"the video {path} holds no frame: restore it from a copy")
    times, frames = zip(*decoded, strict=True)
    return np.asarray(times), np.stack(frames)


def _to_env_image(frames: np.ndarray, space: spaces.Box) -> np.ndarray:
    """(N, H, W, 3) RGB frames → the env's (N, C, h, w), resized as this package's cameras resize."""
    import cv2

    channels, height, width = space.shape
    if frames.shape[1:3] != (height, width):
        frames = np.stack([cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA) for frame in frames])
    if channels == 1:
        frames = np.stack([cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY) for frame in frames])[..., None]
    return np.ascontiguousarray(frames.transpose(0, 3, 1, 2)).astype(np.uint8)


def _frames_of(root: pathlib.Path, info: dict, feature: str, table: Any, episode_rows: list[dict]) -> np.ndarray:
    """:return: Every frame of an image or video feature in the table's row order, (N, H, W, 3) RGB as decoded"""
    if info["features"][feature]["dtype"] == "image":
        cells = table.column(feature).to_pylist()
        return np.stack([_decode_png(cell["bytes"] if isinstance(cell, dict) else cell) for cell in cells])
    fps = float(info["fps"])
    rows = {int(row["episode_index"]): row for row in episode_rows}
    decoded: dict[pathlib.Path, tuple[np.ndarray, np.ndarray]] = {}
    frames = []
    episode_of_frame = _column(table, "episode_index").astype(int)
    for episode_index, timestamp in zip(episode_of_frame, _column(table, "timestamp").astype(float), strict=True):
        row = rows.get(int(episode_index))
        if row is None or row.get(f"videos/{feature}/chunk_index") is None:
            raise DemonstrationError(f"meta/episodes of {root} has no video of {feature} for episode {episode_index}")
        path = root / info["video_path"].format(
            video_key=feature, chunk_index=row[f"videos/{feature}/chunk_index"], file_index=row[f"videos/{feature}/file_index"]
        )
        if path not in decoded:
            decoded[path] = decode_video(path)
        times, video = decoded[path]
        # Episodes follow one another in a video file: a frame's time is its episode's start plus its timestamp.
        wanted = row[f"videos/{feature}/from_timestamp"] + timestamp
        nearest = int(np.argmin(np.abs(times - wanted)))
        if abs(times[nearest] - wanted) > 0.5 / fps:
            raise DemonstrationError(
                f"{path} has no frame at {wanted:.3f} s (episode {episode_index}; the nearest is at {times[nearest]:.3f} s): "
                "the video and the data files disagree; restore the dataset from a copy"
            )
        frames.append(video[nearest])
    return np.stack(frames)


def _check_features(
    root: pathlib.Path,
    features: dict,
    observation_features: dict[str, str],
    subspaces: dict,
    keys: LeRobotKeys,
    action_space: spaces.Box,
) -> list[int]:
    """:return: The dataset's action entries that make the env's action"""
    missing = [name for name in (*observation_features.values(), keys.action, keys.reward) if name not in features]
    if missing:
        raise DemonstrationError(
            f"LeRobotDataset {root} has no feature {missing} (it has {sorted(features)}): map the env's keys to its "
            "features with LeRobotKeys(observations={env key: feature}, action=..., reward=...)"
        )
    for key, feature in observation_features.items():
        spec, space, name = features[feature], subspaces[key], key or "observation"
        if spec["dtype"] in ("image", "video") and not is_camera(space):
            raise DemonstrationError(f"{feature} is a camera in {root} but the env's {name} is {space}: map another feature")
        if spec["dtype"] not in ("image", "video") and tuple(spec["shape"]) != space.shape:
            raise DemonstrationError(
                f"{feature} has shape {tuple(spec['shape'])} in {root} but the env's {name} has {space.shape}: record "
                "with the env the model is built for, or map another feature"
            )
    shape = tuple(features[keys.action]["shape"])
    indices = list(keys.action_indices) if keys.action_indices is not None else list(range(shape[0]))
    if len(shape) != 1 or len(indices) != action_space.shape[0] or not all(0 <= index < shape[0] for index in indices):
        raise DemonstrationError(
            f"{keys.action} has shape {shape} in {root} but the env's action has shape {action_space.shape}: pass "
            f"LeRobotKeys(action_indices=[...]) naming the dataset's entries of the env's {action_space.shape[0]}"
        )
    return indices


#: What meta/episodes says of where each episode's frames are.
EPISODE_BOUNDS = ["episode_index", "length", "dataset_from_index", "dataset_to_index"]


def check_against_metadata(root: pathlib.Path, info: dict[str, Any], table: Any, episode_rows: list[dict]) -> None:
    """
    The data files must hold exactly the frames ``meta/info.json`` and ``meta/episodes`` list: every episode complete,
    its ``frame_index`` 0, 1, ... without a gap and its rows where meta/episodes puts them. A missing data file would
    otherwise drop episodes unnoticed, and a gap would pair a frame with the wrong next observation.

    :param root: The dataset's folder
    :param info: Its ``meta/info.json``
    :param table: Its data files' rows, in ``index`` order
    :param episode_rows: Its ``meta/episodes`` rows
    :raises DemonstrationError: Naming the first mismatch and the fix
    """
    restore = "restore the dataset's data/ from a copy (or record the episodes again)"
    total_frames, total_episodes = info.get("total_frames"), info.get("total_episodes")
    if total_frames is not None and total_frames != len(table):
        raise DemonstrationError(
            f"{root}: meta/info.json counts {total_frames} frames, its data files hold {len(table)}: a data file is missing "
            f"or cut off; {restore}"
        )
    bounds = {int(row["episode_index"]): row for row in episode_rows}
    if total_episodes is not None and total_episodes != len(bounds):
        raise DemonstrationError(
            f"{root}: meta/info.json counts {total_episodes} episodes, meta/episodes lists {len(bounds)}: the metadata is "
            "damaged; restore meta/ from a copy"
        )
    episode_index = _column(table, "episode_index").astype(np.int64)
    frame_index = _column(table, "frame_index").astype(np.int64)
    index = _column(table, "index").astype(np.int64)
    present = np.unique(episode_index)
    for number in present:
        rows = np.flatnonzero(episode_index == number)
        frames = frame_index[rows]
        jump = np.flatnonzero(frames != np.arange(len(frames)))
        if len(jump) and frames[int(jump[0])] == 0:
            raise DemonstrationError(
                f"{root}, episode {int(number)}: frame_index starts again at 0 at its frame {int(jump[0])}: the frames of "
                "two recordings were merged under one episode_index; give each episode its own episode_index (and its "
                "own row in meta/episodes)"
            )
        if len(jump):
            at = int(jump[0])
            before = f"from {int(frames[at - 1])} to {int(frames[at])}" if at else f"starts at {int(frames[0])}"
            raise DemonstrationError(
                f"{root}, episode {int(number)}: frame_index {before}: frames are missing, and a frame would be paired "
                f"with the wrong next observation; {restore}"
            )
        row = bounds.get(int(number))
        if row is None:
            continue  # named below
        start, stop = int(row["dataset_from_index"]), int(row["dataset_to_index"])
        if int(row["length"]) != len(rows) or not np.array_equal(index[rows], np.arange(start, stop)):
            raise DemonstrationError(
                f"{root}, episode {int(number)}: meta/episodes puts {int(row['length'])} frames at index {start}-{stop - 1}, "
                f"the data files hold {len(rows)} at {int(index[rows[0]])}-{int(index[rows[-1]])}: {restore}"
            )
    absent = sorted(set(bounds) - set(present.tolist()))
    unlisted = sorted(set(present.tolist()) - set(bounds))
    if absent or unlisted:
        what = f"lack episodes {absent[:5]}" if absent else f"hold episodes {unlisted[:5]} that meta/episodes does not list"
        raise DemonstrationError(f"{root}: the data files {what}: {restore}")


def read_lerobot_dataset(
    root: str | os.PathLike,
    observation_space: spaces.Space,
    action_space: spaces.Box,
    keys: LeRobotKeys | None = None,
) -> list[LeRobotEpisode]:
    """
    Read a LeRobotDataset's episodes in the env's spaces (cameras decoded only for the keys the space names, resized
    to its size), each checked as :func:`~silri_envs.demonstrations.validate_episode` checks a demonstration.

    :param root: The dataset's folder (holding ``meta/`` and ``data/``)
    :param observation_space: The env's observation space
    :param action_space: The env's action space
    :param keys: Where the dataset keeps what the env names; None for LeRobot's gym-hil names
    :return: The episodes in ``episode_index`` order
    :raises DemonstrationError: naming the dataset, episode and feature that do not fit, and the fix
    """
    root = pathlib.Path(root)
    keys = keys or LeRobotKeys()
    info = read_info(root)
    features: dict[str, dict] = info.get("features", {})
    observation_features = map_observation_features(observation_space, keys)
    subspaces = observation_subspaces(observation_space)
    indices = _check_features(root, features, observation_features, subspaces, keys, action_space)
    table = _read_parquet_folder(root / "data")
    stored = [name for name, spec in features.items() if spec["dtype"] != "video"]
    absent = sorted(set(stored) - set(table.column_names))
    if absent:
        raise DemonstrationError(f"the data files of {root} lack the columns {absent} that meta/info.json lists: restore it")
    table = table.take(np.argsort(_column(table, "index"), kind="stable"))
    has_videos = any(features[feature]["dtype"] == "video" for feature in observation_features.values())
    episode_rows = (
        _read_parquet_folder(root / "meta" / "episodes").to_pylist()
        if has_videos
        else _read_parquet_folder(root / "meta" / "episodes", columns=EPISODE_BOUNDS).to_pylist()
    )
    check_against_metadata(root, info, table, episode_rows)

    episode_index = _column(table, "episode_index").astype(np.int64)
    n_frames = len(episode_index)
    observations: dict[str, np.ndarray] = {}
    for key, feature in observation_features.items():
        if features[feature]["dtype"] in ("image", "video"):
            observations[key] = _to_env_image(_frames_of(root, info, feature, table, episode_rows), subspaces[key])
        else:
            observations[key] = _column(table, feature).reshape(n_frames, *subspaces[key].shape)
    actions = _column(table, keys.action).reshape(n_frames, -1)[:, indices]
    rewards = _column(table, keys.reward).reshape(-1).astype(np.float32)
    done = _column(table, keys.done).reshape(-1).astype(bool) if keys.done in features else np.zeros(n_frames, bool)
    truncated = _column(table, keys.truncated).reshape(-1).astype(bool) if keys.truncated in features else None
    intervened = _column(table, keys.intervention).reshape(-1).astype(float) > 0.5 if keys.intervention in features else None

    episodes = []
    for number in np.unique(episode_index):
        rows = np.flatnonzero(episode_index == number)
        last = np.zeros(len(rows), bool)
        last[-1] = True
        ended = done[rows]
        time_limit = truncated[rows] if truncated is not None else np.zeros(len(rows), bool)
        terminations = ended & ~time_limit
        truncations = (time_limit | (last & ~ended)) & ~terminations

        # T + 1 observations: the last frame's own observation stands for the one after it, which LeRobot does not store.
        with_next = np.r_[rows, rows[-1]]
        episode_observations: Any = {key: values[with_next] for key, values in observations.items()}
        if not isinstance(observation_space, spaces.Dict):
            episode_observations = episode_observations[""]
        try:
            checked = validate_episode(
                observation_space, action_space, episode_observations, actions[rows], rewards[rows], terminations, truncations
            )
        except DemonstrationError as error:
            raise DemonstrationError(f"LeRobotDataset {root}, episode {int(number)}: {error}") from None
        episodes.append(
            LeRobotEpisode(
                **vars(checked),
                intervened=intervened[rows] if intervened is not None else None,
                episode_index=int(number),
            )
        )
    if not episodes:
        raise DemonstrationError(f"LeRobotDataset {root} holds no frame: record some episodes first")
    return episodes


# ---------------------------------------------------------------------------------------------------- writing
