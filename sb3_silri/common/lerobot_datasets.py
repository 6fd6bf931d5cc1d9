"""LeRobotDatasets (format v3.0) read into this package's buffers and written from what it records.

A LeRobotDataset is parquet, JSON and mp4 (``meta/info.json``, ``meta/episodes/``, ``meta/tasks.parquet``,
``meta/stats.json``, ``data/chunk-*/file-*.parquet``, ``videos/<camera>/chunk-*/file-*.mp4``): this module reads and
writes it with pyarrow and PyAV (``pip install "sb3-silri[lerobot]"``) and never imports ``lerobot``, whose torch pin
cannot share a venv with this package. Each frame holds the observation before the frame's action, the action, and
``next.reward`` / ``next.done``; LeRobot stores no observation after an episode's last action, so, as LeRobot's own
conversion to transitions does, the last frame's next observation is its own observation (its target does not
bootstrap when the episode terminated). A human-in-the-loop log flags takeovers in
``complementary_info.is_intervention``, as LeRobot's ``ReplayBuffer.to_lerobot_dataset`` writes it.
"""

import contextlib
import json
import os
import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_silri.common.demonstrations import DemonstrationError, Episode, validate_episode

#: The format this module reads and writes (LeRobot's ``CODEBASE_VERSION`` since lerobot 0.4).
CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
#: Files per chunk folder, and the size limits LeRobot records in info.json (this writer puts one episode per file).
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
#: Video codecs tried in order: LeRobot's default first, then what an ffmpeg build without SVT-AV1 has.
VIDEO_CODECS = ("libsvtav1", "libx264", "h264", "mpeg4")
#: The feature names of every LeRobot frame besides its data.
INDEX_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}


@dataclass(frozen=True)
class LeRobotKeys:
    """
    Where a LeRobotDataset keeps what the env calls its observation keys, action, reward and flags.

    :param observations: Env observation key → LeRobot feature (``""`` for a Box observation space); None uses
        :func:`default_observation_features`, LeRobot's names for gym-hil (``agent_pos`` → ``observation.state``,
        camera ``front`` → ``observation.images.front``)
    :param action: The action feature
    :param action_indices: Which entries of the dataset's action make the env's action, in the env's order (None: all)
    :param reward: The reward feature
    :param done: The end-of-episode flag (LeRobot sets it for terminations and time limits alike)
    :param truncated: The time-limit flag this package's writer adds; a dataset without it has only terminations,
        and an episode that ends without ``done`` ends by truncation
    :param intervention: The per-frame takeover flag of a human-in-the-loop log
    """

    observations: Mapping[str, str] | None = None
    action: str = "action"
    action_indices: Sequence[int] | None = None
    reward: str = "next.reward"
    done: str = "next.done"
    truncated: str = "next.truncated"
    intervention: str = "complementary_info.is_intervention"


@dataclass
class LeRobotEpisode(Episode):
    """
    An :class:`~sb3_silri.common.demonstrations.Episode` read from a LeRobotDataset.

    :param intervened: Per step, whether the person executed the action (None when the dataset has no such flag:
        every step is the person's, a recording of demonstrations)
    :param episode_index: The episode's ``episode_index`` in the dataset
    """

    intervened: np.ndarray | None = None
    episode_index: int = 0


def is_camera(space: spaces.Space) -> bool:
    """:return: Whether the space is a channel-first uint8 image, as this package's cameras give"""
    return isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) == 3 and space.shape[0] in (1, 3)


def default_observation_features(observation_space: spaces.Space) -> dict[str, str]:
    """
    :param observation_space: The env's observation space (Box, or Dict of Box)
    :return: Env key → LeRobot feature, with LeRobot's names: cameras ``observation.images.<key>``, the robot's state
        (``agent_pos``, else ``observation``, else ``state``) ``observation.state``, the rest ``observation.<key>``
        (so gym-hil's ``environment_state`` is LeRobot's ``observation.environment_state``)
    """
    if not isinstance(observation_space, spaces.Dict):
        return {"": "observation.image" if is_camera(observation_space) else "observation.state"}
    keys = list(observation_space.spaces)
    state_key = next((key for key in ("agent_pos", "observation", "state") if key in keys), None)
    return {
        key: (
            f"observation.images.{key}"
            if is_camera(observation_space[key])
            else "observation.state"
            if key == state_key
            else f"observation.{key}"
        )
        for key in keys
    }


def _subspaces(observation_space: spaces.Space) -> dict[str, spaces.Box]:
    if isinstance(observation_space, spaces.Dict):
        return dict(observation_space.spaces)  # type: ignore[arg-type]
    return {"": observation_space}  # type: ignore[dict-item]


def _observation_features(observation_space: spaces.Space, keys: LeRobotKeys) -> dict[str, str]:
    mapping = dict(keys.observations) if keys.observations is not None else default_observation_features(observation_space)
    wanted = set(_subspaces(observation_space))
    if set(mapping) != wanted:
        raise ValueError(
            f"LeRobotKeys.observations names env keys {sorted(mapping)}, but the observation space has {sorted(wanted)}: "
            "map each env key to one LeRobot feature"
        )
    if len(set(mapping.values())) != len(mapping):
        raise ValueError(f"LeRobotKeys.observations maps two env keys to one feature: {mapping}")
    return mapping


# ---------------------------------------------------------------------------------------------------- reading


def _require(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(
            f"LeRobotDatasets need {module.split('.')[0]}: pip install 'sb3-silri[lerobot]' (pyarrow and av)"
        ) from None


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
    pq = _require("pyarrow.parquet")
    pa = _require("pyarrow")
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
    pa = _require("pyarrow")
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
    av = _require("av")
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
    to its size), each checked as :func:`~sb3_silri.common.demonstrations.validate_episode` checks a demonstration.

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
    observation_features = _observation_features(observation_space, keys)
    subspaces = _subspaces(observation_space)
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


def _feature_stats(values: np.ndarray, image: bool) -> dict[str, list]:
    """LeRobot's per-episode statistics of one feature: per channel in [0, 1] for images, per entry otherwise."""
    if image:  # (N, C, H, W) uint8 → per channel, shaped (C, 1, 1) as LeRobot stores them
        samples = values.transpose(0, 2, 3, 1).reshape(-1, values.shape[1]).astype(np.float64) / 255.0
        shape: tuple[int, ...] = (values.shape[1], 1, 1)
    else:
        samples = values.reshape(len(values), -1).astype(np.float64)
        shape = samples.shape[1:]
    stats = {
        "min": samples.min(axis=0),
        "max": samples.max(axis=0),
        "mean": samples.mean(axis=0),
        "std": samples.std(axis=0),
        **{f"q{round(q * 100):02d}": np.quantile(samples, q, axis=0) for q in QUANTILES},
    }
    result = {name: value.reshape(shape).tolist() for name, value in stats.items()}
    result["count"] = [len(values)]
    return result


def _aggregate_stats(per_episode: list[dict[str, dict[str, list]]]) -> dict[str, dict[str, list]]:
    """Pooled statistics over episodes, as LeRobot aggregates them (quantiles: the count-weighted mean)."""
    pooled: dict[str, dict[str, list]] = {}
    for feature in per_episode[0]:
        entries = [episode[feature] for episode in per_episode]
        counts = np.array([entry["count"][0] for entry in entries], dtype=np.float64)
        total = counts.sum()

        def weighted(name: str, entries: list = entries, counts: np.ndarray = counts, total: float = total) -> np.ndarray:
            stacked = np.array([entry[name] for entry in entries])
            return np.tensordot(counts, stacked, axes=1) / total

        mean = weighted("mean")
        variance = (
            sum(
                count * (np.array(entry["std"]) ** 2 + (np.array(entry["mean"]) - mean) ** 2)
                for count, entry in zip(counts, entries, strict=True)
            )
            / total
        )
        pooled[feature] = {
            "min": np.min([entry["min"] for entry in entries], axis=0).tolist(),
            "max": np.max([entry["max"] for entry in entries], axis=0).tolist(),
            "mean": mean.tolist(),
            "std": np.sqrt(variance).tolist(),
            "count": [int(total)],
            **{f"q{round(q * 100):02d}": weighted(f"q{round(q * 100):02d}").tolist() for q in QUANTILES},
        }
    return pooled


def _encode_video(path: pathlib.Path, frames: np.ndarray, fps: int, codecs: Sequence[str]) -> None:
    """Encode (N, H, W, 3) uint8 RGB frames as LeRobot does (yuv420p, a key frame every 2 frames, crf 30)."""
    av = _require("av")
    path.parent.mkdir(parents=True, exist_ok=True)
    codec = next((name for name in codecs if _has_encoder(av, name)), None)
    if codec is None:
        raise RuntimeError(f"this ffmpeg build (PyAV {av.__version__}) has none of the video encoders {list(codecs)}")
    options = {"g": "2", "crf": "30"} if codec != "mpeg4" else {"g": "2", "qscale": "2"}
    if codec == "libsvtav1":
        options["preset"] = "12"
    with av.open(str(path), "w", format="mp4") as container:
        stream = container.add_stream(codec, rate=fps, options=options)
        stream.width, stream.height = frames.shape[2], frames.shape[1]
        stream.pix_fmt = "yuv420p"
        stream.time_base = Fraction(1, fps)
        for number, image in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = number
            frame.time_base = Fraction(1, fps)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _has_encoder(av: Any, name: str) -> bool:
    try:
        av.codec.Codec(name, "w")
    except (ValueError, av.FFmpegError):  # PyAV's UnknownCodecError is a ValueError
        return False
    return True


def _video_info(path: pathlib.Path) -> dict[str, Any]:
    av = _require("av")
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": False,
        }


def _os_reason(error: OSError) -> str:
    """:return: The OS's words for ``error`` (pyarrow's OSErrors carry the number without them)"""
    return os.strerror(error.errno) if error.errno else (error.strerror or str(error))


def _write_atomically(path: pathlib.Path, write: Any) -> None:
    """Write through a temporary sibling and rename it into place: an interrupted or failed write leaves the old file
    (and no partial one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.partial")
    try:
        write(temporary)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    os.replace(temporary, path)


class LeRobotDatasetWriter:
    """
    Write episodes as a LeRobotDataset v3.0 that LeRobot's ``LeRobotDataset(repo_id, root=...)`` opens: one data file
    and one video per camera for each episode, and the metadata written again after each episode, so that a stopped
    recording keeps every complete episode and the folder is a valid dataset after each one.

    :param root: The dataset's folder; it must not exist or be empty (nothing is overwritten)
    :param observation_space: The env's observation space
    :param action_space: The env's action space
    :param fps: The control frequency (frames per second of the dataset and its videos)
    :param task: The task's description (LeRobot's ``task``)
    :param keys: Where to put what the env names; None for LeRobot's gym-hil names
    :param robot_type: LeRobot's ``robot_type`` field
    :param use_videos: Cameras as mp4 videos (lossy, LeRobot's default) or as PNG images inside the parquet files
    :param with_interventions: Write the per-frame takeover flag (an intervention log rather than demonstrations)
    :param video_codecs: Encoders tried in order
    """

    def __init__(
        self,
        root: str | os.PathLike,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        fps: int,
        task: str = "",
        keys: LeRobotKeys | None = None,
        robot_type: str | None = None,
        use_videos: bool = True,
        with_interventions: bool = False,
        video_codecs: Sequence[str] = VIDEO_CODECS,
    ):
        self.root = pathlib.Path(root)
        if self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
            raise FileExistsError(f"{self.root} exists and is not empty: give a new folder for the LeRobotDataset")
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            (self.root / ".writable").write_bytes(b"")
            (self.root / ".writable").unlink()
        except OSError as error:
            raise OSError(
                error.errno, f"{self.root} cannot be written ({error.strerror or error}): give a --root this user can write"
            ) from None
        if not isinstance(fps, int) or fps <= 0:
            raise ValueError(f"fps must be a positive integer (the control frequency), got {fps!r}")
        _require("pyarrow")
        if use_videos:
            _require("av")
        self.keys = keys or LeRobotKeys()
        self.observation_space, self.action_space = observation_space, action_space
        self.observation_features = _observation_features(observation_space, self.keys)
        self.fps, self.task, self.robot_type = fps, task, robot_type
        self.use_videos, self.with_interventions, self.video_codecs = use_videos, with_interventions, tuple(video_codecs)
        subspaces = _subspaces(observation_space)
        self.features: dict[str, dict[str, Any]] = {}
        for key, feature in self.observation_features.items():
            space = subspaces[key]
            if is_camera(space):
                channels, height, width = space.shape
                self.features[feature] = {
                    "dtype": "video" if use_videos else "image",
                    "shape": [height, width, channels],
                    "names": ["height", "width", "channels"],
                }
            else:
                self.features[feature] = {"dtype": "float32", "shape": list(space.shape), "names": None}
        self.features[self.keys.action] = {"dtype": "float32", "shape": list(action_space.shape), "names": None}
        self.features[self.keys.reward] = {"dtype": "float32", "shape": [1], "names": None}
        self.features[self.keys.done] = {"dtype": "bool", "shape": [1], "names": None}
        self.features[self.keys.truncated] = {"dtype": "bool", "shape": [1], "names": None}
        if with_interventions:
            # float32, as LeRobot's ReplayBuffer.to_lerobot_dataset writes its complementary_info
            self.features[self.keys.intervention] = {"dtype": "float32", "shape": [1], "names": None}
        for name, dtype in INDEX_FEATURES.items():
            self.features[name] = {"dtype": dtype, "shape": [1], "names": None}
        self.episodes: list[dict[str, Any]] = []
        self.episode_stats: list[dict[str, dict[str, list]]] = []
        self.total_frames = 0

    @property
    def video_keys(self) -> list[str]:
        return [name for name, spec in self.features.items() if spec["dtype"] == "video"]

    def add_episode(
        self,
        observations: Any,
        actions: np.ndarray,
        rewards: np.ndarray,
        terminations: np.ndarray,
        truncations: np.ndarray | None = None,
        intervened: np.ndarray | None = None,
    ) -> None:
        """
        Append one episode (checked as a demonstration is) and rewrite the metadata.

        :param observations: T + 1 observations in the env's units (the last, after the last action, is not stored:
            LeRobot's format has no place for it)
        :param actions: T executed actions in env units
        :param rewards: T rewards
        :param terminations: T termination flags
        :param truncations: T truncation flags
        :param intervened: T takeover flags (required with ``with_interventions``)
        """
        episode = validate_episode(
            self.observation_space, self.action_space, observations, actions, rewards, terminations, truncations
        )
        n_steps = len(episode.actions)
        if self.with_interventions:
            if intervened is None or np.shape(intervened) != (n_steps,):
                raise ValueError(
                    f"an intervention log needs one takeover flag per step ({n_steps}), got {np.shape(intervened)}"
                )
        elif intervened is not None:
            raise ValueError("this writer records demonstrations: build it with with_interventions=True to store takeovers")
        pa, pq = _require("pyarrow"), _require("pyarrow.parquet")
        episode_index = len(self.episodes)
        chunk_index, file_index = divmod(episode_index, CHUNKS_SIZE)
        frames = {
            feature: (episode.observations[key] if isinstance(episode.observations, dict) else episode.observations)[:n_steps]
            for key, feature in self.observation_features.items()
        }
        columns: dict[str, Any] = {}
        stats: dict[str, dict[str, list]] = {}
        for feature, values in frames.items():
            spec = self.features[feature]
            if spec["dtype"] in ("image", "video"):
                stats[feature] = _feature_stats(values, image=True)
                if spec["dtype"] == "image":
                    columns[feature] = pa.array(
                        [{"bytes": _encode_png(frame), "path": None} for frame in values],
                        type=pa.struct([("bytes", pa.binary()), ("path", pa.string())]),
                    )
            else:
                columns[feature] = _fixed_size_list(pa, values.astype(np.float32))
                stats[feature] = _feature_stats(values, image=False)
        columns[self.keys.action] = _fixed_size_list(pa, episode.actions.astype(np.float32))
        stats[self.keys.action] = _feature_stats(episode.actions, image=False)
        flags = {
            self.keys.reward: episode.rewards.astype(np.float32),
            self.keys.done: episode.terminations | episode.truncations,
            self.keys.truncated: episode.truncations & ~episode.terminations,
        }
        if self.with_interventions:
            flags[self.keys.intervention] = np.asarray(intervened, dtype=np.float32)
        frame_index = np.arange(n_steps, dtype=np.int64)
        flags.update(
            timestamp=(frame_index / self.fps).astype(np.float32),
            frame_index=frame_index,
            episode_index=np.full(n_steps, episode_index, dtype=np.int64),
            index=np.arange(self.total_frames, self.total_frames + n_steps, dtype=np.int64),
            task_index=np.zeros(n_steps, dtype=np.int64),
        )
        for name, values in flags.items():
            columns[name] = pa.array(values)
            stats[name] = _feature_stats(np.asarray(values, dtype=np.float64), image=False)

        data_path = self.root / DATA_PATH.format(chunk_index=chunk_index, file_index=file_index)
        table = pa.table(columns)
        written: list[pathlib.Path] = []
        try:
            _write_atomically(data_path, lambda path: pq.write_table(table, path, compression="snappy"))
            written.append(data_path)
            row: dict[str, Any] = {
                "episode_index": episode_index,
                "tasks": [self.task],
                "length": n_steps,
                "data/chunk_index": chunk_index,
                "data/file_index": file_index,
                "dataset_from_index": self.total_frames,
                "dataset_to_index": self.total_frames + n_steps,
            }
            for feature in self.video_keys:
                video_path = self.root / VIDEO_PATH.format(video_key=feature, chunk_index=chunk_index, file_index=file_index)
                images = np.ascontiguousarray(frames[feature].transpose(0, 2, 3, 1))
                if images.shape[-1] == 1:
                    images = np.repeat(images, 3, axis=-1)
                written.append(video_path)
                _write_atomically(
                    video_path, lambda path, images=images: _encode_video(path, images, self.fps, self.video_codecs)
                )
                if "info" not in self.features[feature]:
                    self.features[feature]["info"] = _video_info(video_path)
                row.update(
                    {
                        f"videos/{feature}/chunk_index": chunk_index,
                        f"videos/{feature}/file_index": file_index,
                        f"videos/{feature}/from_timestamp": 0.0,
                        f"videos/{feature}/to_timestamp": n_steps / self.fps,
                    }
                )
            row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = 0, 0
            for feature, feature_stats in stats.items():
                for name, value in feature_stats.items():
                    row[f"stats/{feature}/{name}"] = value
            self.episodes.append(row)
            self.episode_stats.append(stats)
            self.total_frames += n_steps
            self._write_metadata()
        except OSError as error:
            self._forget_episode(episode_index, written)
            raise OSError(
                error.errno,
                f"episode {episode_index} could not be written into {self.root} ({_os_reason(error)}): free space on "
                f"that disk, or give another --root; the {len(self.episodes)} episodes before it are intact",
            ) from None

    def _forget_episode(self, episode_index: int, written: list[pathlib.Path]) -> None:
        """Undo an episode that failed part-way: its files go, and the metadata lists the episodes before it again."""
        for path in written:
            path.unlink(missing_ok=True)
        if self.episodes and self.episodes[-1]["episode_index"] == episode_index:
            self.total_frames -= self.episodes.pop()["length"]
            self.episode_stats.pop()
            with contextlib.suppress(OSError):  # the disk may still be full: the previous metadata then stays
                self._write_metadata()

    def _write_metadata(self) -> None:
        pa, pq = _require("pyarrow"), _require("pyarrow.parquet")
        import pandas as pd

        episodes = pa.Table.from_pylist(self.episodes)
        _write_atomically(
            self.root / EPISODES_PATH.format(chunk_index=0, file_index=0),
            lambda path: pq.write_table(episodes, path, compression="snappy"),
        )
        tasks = pd.DataFrame({"task_index": [0]}, index=[self.task])
        _write_atomically(self.root / "meta" / "tasks.parquet", lambda path: tasks.to_parquet(path))
        stats = _aggregate_stats(self.episode_stats)
        _write_atomically(self.root / "meta" / "stats.json", lambda path: path.write_text(json.dumps(stats, indent=4)))
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": len(self.episodes),
            "total_frames": self.total_frames,
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": self.fps,
            "splits": {"train": f"0:{len(self.episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.video_keys else None,
            "features": self.features,
        }
        _write_atomically(self.root / "meta" / "info.json", lambda path: path.write_text(json.dumps(info, indent=4)))


def _fixed_size_list(pa: Any, values: np.ndarray) -> Any:
    values = values.reshape(len(values), -1)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def _encode_png(frame: np.ndarray) -> bytes:
    """A channel-first uint8 frame as PNG bytes (what LeRobot embeds for an ``image`` feature)."""
    import cv2

    image = frame.transpose(1, 2, 0)
    image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.shape[-1] == 3 else image
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("OpenCV could not encode a frame as PNG")
    return encoded.tobytes()
