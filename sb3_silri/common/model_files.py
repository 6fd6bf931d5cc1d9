"""The files of a model of this package beside SB3's: the zip (with the count of intervened transitions and whether the
networks expect normalised observations), D_R's pickle with D_I beside it or inside it, D_I alone as numpy arrays, and
a one-line refusal when a zip holds another algorithm's networks. The host is an
:class:`~sb3_silri.common.interventions.InterventionMixin`."""

import os
import pathlib
import warnings
from collections.abc import Iterable
from typing import Any

import torch as th


def _npz_path(path: str | pathlib.Path) -> str:
    """:return: ``path`` with a ``.npz`` suffix"""
    if str(path).endswith(".pkl"):
        raise ValueError(
            f"{path} is a pickle, which can run code when it is read, and D_I is never read from one: give the .npz file "
            "that save_intervention_buffer() writes"
        )
    return str(path) if str(path).endswith(".npz") else f"{path}.npz"


#: Where D_I's arrays travel inside a replay-buffer pickle written to a file object (one pickle, no file beside it).
EMBEDDED_INTERVENTION_BUFFER = "_sb3_silri_intervention_buffer_npz"


def _intervention_path_beside(path: Any) -> str | None:
    """:return: Where D_I goes beside SB3's replay-buffer pickle at ``path`` (None for a file object)"""
    if not isinstance(path, str | os.PathLike):
        return None
    text = os.fspath(path)
    return (text[: -len(".pkl")] if text.endswith(".pkl") else text) + ".intervention.npz"


class ModelFilesMixin:
    """SB3's ``save``/``load`` and buffer files, extended to D_I (which a model keeps out of its zip)."""

    intervention_replay: Any
    replay_buffer: Any
    intervention_buffer: Any
    intervention_buffer_size: int
    n_intervened_transitions: int
    n_demonstration_transitions: int
    normalized_observations: bool
    device: th.device

    def save(self, path: Any, exclude: Iterable[str] | None = None, include: Iterable[str] | None = None) -> None:
        """
        SB3's ``save``, with the count of intervened transitions (kept by D_I's writer, which stays out of the zip).

        :param path: Where to write the zip
        :param exclude: Parameters not to save, besides the defaults
        :param include: Parameters to save that are excluded by default
        """
        self.__dict__["n_intervened_transitions"] = self.n_intervened_transitions
        # Whether the networks expect normalised observations: an export of the loaded model (which has no
        # VecNormalize) refuses to go without the statistics.
        normalizer = self.get_vec_normalize_env()  # type: ignore[attr-defined]
        if normalizer is not None:
            self.normalized_observations = bool(normalizer.norm_obs)
        try:
            super().save(path, exclude=exclude, include=include)  # type: ignore[misc]
        finally:
            del self.__dict__["n_intervened_transitions"]

    def save_replay_buffer(self, path: Any) -> None:
        """
        SB3's ``save_replay_buffer`` (D_R as a pickle), and D_I beside it (:meth:`save_intervention_buffer`, in
        ``<path>.intervention.npz``): SB3's resume recipe (``CheckpointCallback(save_replay_buffer=True)``, then
        ``load`` and ``load_replay_buffer``) keeps the human's data. :meth:`save_checkpoint` keeps everything a run
        needs, without pickle.

        :param path: Where SB3 writes D_R (a path), or a file object: one pickle then, D_I's arrays inside it on D_R's
            buffer object, which SB3's ``load_replay_buffer`` reads as it is and this class's takes D_I back from
        """
        beside = _intervention_path_beside(path)
        if beside is not None:
            super().save_replay_buffer(path)  # type: ignore[misc]
            self.save_intervention_buffer(beside)
            return
        import tempfile

        with tempfile.TemporaryDirectory() as folder:
            self.save_intervention_buffer(os.path.join(folder, "intervention_buffer.npz"))
            with open(os.path.join(folder, "intervention_buffer.npz"), "rb") as file:
                self.replay_buffer.__dict__[EMBEDDED_INTERVENTION_BUFFER] = file.read()
        try:
            super().save_replay_buffer(path)  # type: ignore[misc]
        finally:
            del self.replay_buffer.__dict__[EMBEDDED_INTERVENTION_BUFFER]

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """
        SB3's ``load_replay_buffer`` (D_R), and D_I from beside it when :meth:`save_replay_buffer` wrote it there;
        D_I's writer then stores into the loaded buffer.

        :param path: The pickled D_R
        :param truncate_last_traj: As SB3's (only for ``optimize_memory_usage``)
        """
        super().load_replay_buffer(path, truncate_last_traj)  # type: ignore[misc]
        assert self.replay_buffer is not None
        embedded = self.replay_buffer.__dict__.pop(EMBEDDED_INTERVENTION_BUFFER, None)
        self.intervention_replay.replace_online(self.replay_buffer)
        beside = _intervention_path_beside(path)
        if embedded is not None:
            import tempfile

            with tempfile.TemporaryDirectory() as folder:
                with open(os.path.join(folder, "intervention_buffer.npz"), "wb") as file:
                    file.write(embedded)
                self.load_intervention_buffer(os.path.join(folder, "intervention_buffer.npz"))
        elif beside is not None and os.path.exists(beside):
            self.load_intervention_buffer(beside)
        elif self.intervention_buffer.size() == 0 and self.n_intervened_transitions + self.n_demonstration_transitions > 0:
            warnings.warn(
                f"D_I stays empty: no {beside or 'intervention buffer'} beside {path}, although this model recorded "
                f"{self.n_intervened_transitions} intervened and {self.n_demonstration_transitions} demonstration "
                "transitions; load it with load_intervention_buffer(), or checkpoint with save_checkpoint()",
                stacklevel=2,
            )

    @classmethod
    def load(cls, path: Any, env: Any = None, device: th.device | str = "auto", **kwargs: Any) -> Any:
        """
        SB3's ``load``, with one line instead of ``KeyError: 'policy.optimizer'`` when the zip holds another algorithm.

        :param path: A zip written by ``save``
        :param env: The env to attach (as SB3's)
        :param device: Where the networks go
        :param kwargs: SB3's other arguments of ``load``
        :return: The model
        :raises ValueError: If the zip was saved by an algorithm whose networks differ from this one's
        """
        try:
            return super().load(path, env=env, device=device, **kwargs)  # type: ignore[misc]
        except (KeyError, AttributeError) as error:
            from stable_baselines3.common.save_util import load_from_zip_file

            data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
            saved, expected = (data or {}).get("policy_class"), cls.policy_aliases.get("MlpPolicy")
            if not isinstance(saved, type) or expected is None or issubclass(saved, expected):
                raise  # the right algorithm: another fault, shown as it is
            raise ValueError(
                f"{path} holds a model with {saved.__name__} whose networks {cls.__name__} does not have ({error}): load "
                "it with the algorithm class that saved it"
            ) from None

    def save_intervention_buffer(self, path: str | pathlib.Path) -> None:
        """
        Save the intervention buffer D_I (kept out of the model zip, like SB3 keeps the replay buffer out) as numpy
        arrays and a JSON header: reading it back cannot run code, unlike a pickle. Only the filled rows are written.

        :param path: Path of the file (a ``.npz`` suffix is added when missing)
        """
        self.intervention_replay.save_interventions(_npz_path(path))

    def load_intervention_buffer(self, path: str | pathlib.Path) -> None:
        """
        Load an intervention buffer saved by :meth:`save_intervention_buffer`, refusing one recorded in other spaces.

        :param path: Path of the ``.npz`` file (the suffix may be left out)
        """
        self.intervention_replay.load_interventions(_npz_path(path), self.intervention_buffer_size, self.device)
        self._on_intervention_buffer_loaded()

    def _on_intervention_buffer_loaded(self) -> None:
        """Called after :meth:`load_intervention_buffer` replaced D_I."""
