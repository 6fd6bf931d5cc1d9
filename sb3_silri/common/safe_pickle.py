"""Read rl_zoo3's ``vecnormalize.pkl`` without running anything the file names.

rl_zoo3 saves a run's VecNormalize as a pickle, and a pickle names the functions it calls when it is read: a crafted
one runs any command. :func:`load_vecnormalize` reads it with :class:`StatisticsUnpickler`, which resolves only the
exact names a VecNormalize pickle holds (no dotted names, no whole modules), and resolves each of them to an inert
stand-in of this module that records its arguments and state: no function or class of numpy, SB3 or Gymnasium is
called while the file is read. The arrays are then rebuilt from their bytes, and a VecNormalize is assembled from
the statistics alone (its running means, variances and counts, and the clipping it applies).
"""

import io
import pathlib
import pickle
from typing import Any

import numpy as np

#: Module → the exact names a VecNormalize pickle refers to (SB3's VecNormalize and RunningMeanStd, numpy arrays,
#: scalars and random generators, Gymnasium spaces).
ALLOWED_GLOBALS: dict[str, frozenset[str]] = {
    "stable_baselines3.common.vec_env.vec_normalize": frozenset({"VecNormalize"}),
    "stable_baselines3.common.running_mean_std": frozenset({"RunningMeanStd"}),
    "numpy": frozenset({"ndarray", "dtype"}),
    "numpy.core.multiarray": frozenset({"_reconstruct", "scalar"}),
    "numpy._core.multiarray": frozenset({"_reconstruct", "scalar"}),
    "numpy.core.numeric": frozenset({"_frombuffer"}),
    "numpy._core.numeric": frozenset({"_frombuffer"}),
    "numpy.random._pickle": frozenset({"__generator_ctor", "__bit_generator_ctor", "__randomstate_ctor"}),
    "numpy.random.bit_generator": frozenset({"__pyx_unpickle_SeedSequence", "SeedSequence"}),
    "numpy.random._pcg64": frozenset({"PCG64"}),
    "numpy.random._generator": frozenset({"Generator"}),
    "gymnasium.spaces.box": frozenset({"Box"}),
    "gymnasium.spaces.dict": frozenset({"Dict"}),
    "gymnasium.spaces.discrete": frozenset({"Discrete"}),
    "gymnasium.spaces.multi_binary": frozenset({"MultiBinary"}),
    "gymnasium.spaces.multi_discrete": frozenset({"MultiDiscrete"}),
    "collections": frozenset({"OrderedDict"}),
}


class Inert:
    """What a name of :data:`ALLOWED_GLOBALS` becomes while the file is read: built or called, it only records."""

    qualified = ""

    def __new__(cls, *args: Any, **kwargs: Any) -> "Inert":
        instance = super().__new__(cls)
        instance.args, instance.state = args, None
        return instance

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def __setitem__(self, key: Any, value: Any) -> None:  # an OrderedDict's items
        if self.state is None:
            self.state = {}
        self.state[key] = value


_STAND_INS: dict[str, type[Inert]] = {}


def _stand_in(qualified: str) -> type[Inert]:
    if qualified not in _STAND_INS:
        _STAND_INS[qualified] = type(qualified.rsplit(".", 1)[1], (Inert,), {"qualified": qualified})
    return _STAND_INS[qualified]


#: What a pickled tree of parameters (Flax's, HIL-SERL's released encoder) may name beside dicts, lists and strings.
ARRAY_TREE_GLOBALS: dict[str, frozenset[str]] = {
    module: ALLOWED_GLOBALS[module]
    for module in ("numpy", "numpy.core.multiarray", "numpy._core.multiarray", "numpy.core.numeric", "numpy._core.numeric")
} | {"collections": frozenset({"OrderedDict"}), "flax.core.frozen_dict": frozenset({"FrozenDict"})}


class RefusedName(pickle.UnpicklingError):
    """The pickle names something a VecNormalize's statistics never hold."""


class StatisticsUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the exact names of ``allowed`` (:data:`ALLOWED_GLOBALS` by default), each to an
    inert stand-in."""

    def __init__(self, file: Any, allowed: dict[str, frozenset[str]] | None = None):
        super().__init__(file)
        self.allowed = ALLOWED_GLOBALS if allowed is None else allowed

    def find_class(self, module: str, name: str) -> Any:
        if "." in name or name not in self.allowed.get(module, frozenset()):
            raise RefusedName(
                f"the pickle asks for {module}.{name}, which a VecNormalize's statistics never hold: it was not written by "
                "rl_zoo3 for this run, so it is not read"
            )
        return _stand_in(f"{module}.{name}")


def _name(value: Any) -> str:
    return value.qualified.rsplit(".", 1)[1] if isinstance(value, Inert) else ""


def _dtype(record: Any) -> np.dtype:
    if _name(record) != "dtype" or not record.args or not isinstance(record.args[0], str):
        raise pickle.UnpicklingError("an array's dtype in the pickle is not a plain numpy dtype")
    dtype = np.dtype(record.args[0])
    if dtype.fields is not None or dtype.kind == "O":
        raise pickle.UnpicklingError(f"the pickle holds a {dtype} array, which a VecNormalize never has")
    order = record.state[1] if isinstance(record.state, tuple) and len(record.state) > 1 else "|"
    return dtype.newbyteorder(order) if order in "<>" else dtype


def _array(record: Inert) -> np.ndarray:
    """An ndarray from ``_reconstruct``'s state (shape, dtype, Fortran order, bytes) or ``_frombuffer``'s arguments."""
    if _name(record) == "_frombuffer":
        data, dtype, shape, order = record.args
        return np.frombuffer(bytes(data), dtype=_dtype(dtype)).reshape(shape, order=order).copy()
    state = record.state
    if not (isinstance(state, tuple) and len(state) == 5 and isinstance(state[4], bytes | bytearray)):
        raise pickle.UnpicklingError("an array in the pickle is not stored as its bytes")
    _, shape, dtype, fortran, data = state
    return np.frombuffer(bytes(data), dtype=_dtype(dtype)).reshape(shape, order="F" if fortran else "C").copy()


def _plain(value: Any) -> Any:
    """Arrays and scalars rebuilt from their bytes; containers walked; other records left as they are."""
    kind = _name(value)
    if kind in ("_reconstruct", "_frombuffer"):
        return _array(value)
    if kind == "scalar":
        dtype, data = value.args
        return np.frombuffer(bytes(data), dtype=_dtype(dtype))[0]
    if kind == "OrderedDict":
        return {key: _plain(item) for key, item in (value.state or {}).items()}
    if kind == "FrozenDict":  # Flax pickles a FrozenDict as FrozenDict(its dict)
        return _plain(value.args[0]) if value.args else {}
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_plain(item) for item in value)
    return value


def _running_mean_std(record: Any, where: str) -> Any:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    if _name(record) != "RunningMeanStd" or not isinstance(record.state, dict):
        raise pickle.UnpicklingError(f"{where} in the pickle is not a RunningMeanStd")
    state = _plain(record.state)
    statistics = RunningMeanStd(shape=np.shape(state["mean"]))
    statistics.mean = np.asarray(state["mean"], dtype=np.float64)
    statistics.var = np.asarray(state["var"], dtype=np.float64)
    statistics.count = float(state["count"])
    return statistics


def load_vecnormalize(path: str | pathlib.Path) -> Any:
    """
    :param path: rl_zoo3's ``vecnormalize.pkl``
    :return: A VecNormalize (without its env) holding the file's statistics and settings, set to evaluation (its
        statistics frozen): what ``normalize_obs`` and ``normalize_reward`` need
    :raises pickle.UnpicklingError: If the file refers to anything but what a VecNormalize pickle holds, or is damaged
    """
    from stable_baselines3.common.vec_env import VecNormalize

    data = pathlib.Path(path).read_bytes()
    try:
        record = StatisticsUnpickler(io.BytesIO(data)).load()
    except RefusedName as error:
        raise RefusedName(f"{path}: {error}") from None
    except Exception as error:  # a cut-off or garbled file: EOFError, ValueError, struct errors, ...
        raise pickle.UnpicklingError(
            f"{path} is not a readable pickle ({type(error).__name__}: {error}): the run's statistics are damaged"
        ) from None
    if _name(record) != "VecNormalize" or not isinstance(record.state, dict):
        raise pickle.UnpicklingError(f"{path} holds a {_name(record) or type(record).__name__}, not rl_zoo3's VecNormalize")
    state = record.state
    normalizer = VecNormalize.__new__(VecNormalize)
    obs_rms = state.get("obs_rms")
    if isinstance(obs_rms, dict) or _name(obs_rms) == "OrderedDict":
        items = obs_rms.items() if isinstance(obs_rms, dict) else (obs_rms.state or {}).items()
        normalizer.obs_rms = {key: _running_mean_std(value, f"obs_rms[{key!r}]") for key, value in items}
    else:
        normalizer.obs_rms = _running_mean_std(obs_rms, "obs_rms")
    normalizer.ret_rms = _running_mean_std(state["ret_rms"], "ret_rms")
    for name, kind in (("clip_obs", float), ("clip_reward", float), ("gamma", float), ("epsilon", float)):
        normalizer.__dict__[name] = kind(_plain(state[name]))
    normalizer.norm_obs, normalizer.norm_reward = bool(state["norm_obs"]), bool(state["norm_reward"])
    keys = _plain(state.get("norm_obs_keys"))
    normalizer.norm_obs_keys = None if keys is None else [str(key) for key in keys]
    normalizer.training = False
    return normalizer


def load_array_tree(path: str | pathlib.Path) -> Any:
    """
    Read a pickled tree of numpy arrays (nested dicts, lists and tuples; Flax's FrozenDicts read as dicts), such as
    HIL-SERL's released ``resnet10_params.pkl``, without running anything the file names.

    :param path: The pickle
    :return: The tree, with plain dicts and numpy arrays
    :raises pickle.UnpicklingError: If the file names anything but arrays and those containers, or is damaged
    """
    data = pathlib.Path(path).read_bytes()
    try:
        tree = StatisticsUnpickler(io.BytesIO(data), ARRAY_TREE_GLOBALS).load()
    except RefusedName as error:
        message = str(error).replace("which a VecNormalize's statistics never hold", "which a tree of parameters never holds")
        raise RefusedName(f"{path}: {message.replace('by rl_zoo3 for this run', 'as a parameter tree')}") from None
    except Exception as error:
        raise pickle.UnpicklingError(f"{path} is not a readable pickle ({type(error).__name__}: {error})") from None
    return _plain(tree)
