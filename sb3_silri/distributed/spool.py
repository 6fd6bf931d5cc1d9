"""The actor's spool: every step the robot took, on the actor's own disk until a learner checkpoint holds it.

An actor keeps the chunks the learner has not checkpointed in memory, which covers a learner that dies. The spool
covers the actor's own process dying (SIGKILL, a power cut of the robot's computer, an out-of-memory kill): each
step is written as it is recorded, and a restarted actor sends what its earlier incarnation left before its own
steps. A step's file is numpy arrays only (``allow_pickle=False`` on the way back), renamed into place when
complete, so that a file cut off by a kill is never read.
"""

import json
import os
import pathlib
from collections import defaultdict
from typing import Any

import numpy as np

from sb3_silri.distributed.chunks import TransitionChunk


def _json_default(value: Any) -> Any:
    return value.item() if hasattr(value, "item") else str(value)


def _observation_arrays(prefix: str, observation: Any) -> dict[str, np.ndarray]:
    if isinstance(observation, dict):
        return {f"{prefix}/{key}": np.asarray(value) for key, value in observation.items()}
    return {prefix: np.asarray(observation)}


def _observation(data: Any, prefix: str) -> Any:
    if prefix in data.files:
        return data[prefix].copy()
    return {name.split("/", 1)[1]: data[name].copy() for name in data.files if name.startswith(prefix + "/")}


class ActorSpool:
    """
    One actor's spool folder: a file per recorded step, named by incarnation, chunk and step, removed once the
    learner confirms the chunk in a checkpoint.

    :param folder: The folder (on the actor's machine; one per actor id)
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = pathlib.Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            probe = self.folder / ".writable"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as error:
            raise OSError(
                error.errno,
                f"the actor's spool {self.folder} cannot be written ({error.strerror}): give --spool-dir a "
                "folder on a local disk this user can write",
            ) from None

    def _name(self, chunk: TransitionChunk, index: int) -> pathlib.Path:
        return self.folder / f"{chunk.incarnation}-{chunk.sequence:09d}-{index:05d}.npz"

    def write_last_step(self, chunk: TransitionChunk) -> None:
        """Write the step just appended to ``chunk`` (before the next control step)."""
        index = len(chunk) - 1
        arrays = {
            **_observation_arrays("obs", chunk.observations[index]),
            **_observation_arrays("next_obs", chunk.next_observations[index]),
            "action": chunk.actions[index],
            "reward": np.float64(chunk.rewards[index]),
            "terminated": np.bool_(chunk.terminations[index]),
            "truncated": np.bool_(chunk.truncations[index]),
            "human_executed": np.bool_(chunk.intervened[index]),
            "actor_id": np.array(chunk.actor_id),
        }
        if chunk.episode_stats is not None and (chunk.terminations[index] or chunk.truncations[index]):
            arrays["episode_stats"] = np.array(json.dumps(chunk.episode_stats, default=_json_default))
        path = self._name(chunk, index)
        partial = path.with_name(path.name + ".partial")
        with open(partial, "wb") as file:
            np.savez(file, **arrays)
        os.replace(partial, path)

    def forget(self, chunk: TransitionChunk) -> None:
        """Remove ``chunk``'s steps: a learner checkpoint holds them."""
        for index in range(len(chunk)):
            self._name(chunk, index).unlink(missing_ok=True)

    def left_by_earlier_incarnations(self, current: str) -> list[TransitionChunk]:
        """
        :param current: This actor's incarnation (its own steps are not recovered)
        :return: The chunks other incarnations recorded and the learner had not checkpointed, in recording order per
            incarnation; an episode an incarnation was recording when it died ends in a truncation at its last step
        """
        steps: dict[tuple[str, int], list[tuple[int, pathlib.Path]]] = defaultdict(list)
        for path in self.folder.glob("*.npz"):
            incarnation, sequence, index = path.stem.rsplit("-", 2)
            if incarnation != current:
                steps[(incarnation, int(sequence))].append((int(index), path))
        chunks: list[TransitionChunk] = []
        # Incarnations in the order their first surviving file was written, chunks by number within each.
        first_written = {key[0]: min(p.stat().st_mtime for _, p in files) for key, files in steps.items()}
        for incarnation, sequence in sorted(steps, key=lambda key: (first_written[key[0]], key[0], key[1])):
            files = sorted(steps[(incarnation, sequence)])
            chunk = TransitionChunk("", sequence, incarnation=incarnation)
            for index, (number, path) in enumerate(files):
                if number != index:
                    raise ValueError(
                        f"the actor's spool {self.folder} lacks step {index} of chunk {sequence} of incarnation "
                        f"{incarnation}: it was edited by hand; move the folder aside to start without it"
                    )
                with np.load(path, allow_pickle=False) as data:
                    chunk.actor_id = str(data["actor_id"])
                    chunk.observations.append(_observation(data, "obs"))
                    chunk.next_observations.append(_observation(data, "next_obs"))
                    chunk.actions.append(data["action"].astype(np.float32))
                    chunk.rewards.append(float(data["reward"]))
                    chunk.terminations.append(bool(data["terminated"]))
                    chunk.truncations.append(bool(data["truncated"]))
                    chunk.intervened.append(bool(data["human_executed"]))
                    if "episode_stats" in data.files:
                        chunk.episode_stats = json.loads(str(data["episode_stats"]))
            chunks.append(chunk)
        for position, chunk in enumerate(chunks):
            following = chunks[position + 1] if position + 1 < len(chunks) else None
            died_here = following is None or following.incarnation != chunk.incarnation
            if died_here and not (chunk.terminations[-1] or chunk.truncations[-1]):
                chunk.truncations[-1] = True  # the episode it was recording ends where it died, cut short
        return chunks
