"""Read rl_zoo3's ``vecnormalize.pkl`` without letting the file run code.

rl_zoo3 saves a run's VecNormalize as a pickle, and a pickle names the functions it calls when it is read: a crafted
one runs any command. The analysis of a run folder reads it through :class:`StatisticsUnpickler`, which resolves only
the classes a VecNormalize pickle holds (SB3's VecNormalize and RunningMeanStd, numpy arrays and generators,
Gymnasium spaces) and refuses every other name.
"""

import io
import pathlib
import pickle
from typing import Any

#: Module → names a VecNormalize pickle may refer to ("*": any name of that module).
ALLOWED_GLOBALS: dict[str, set[str]] = {
    "stable_baselines3.common.vec_env.vec_normalize": {"VecNormalize"},
    "stable_baselines3.common.running_mean_std": {"RunningMeanStd"},
    "numpy": {"ndarray", "dtype", "float32", "float64", "int64", "uint8", "bool_"},
    "numpy.core.multiarray": {"_reconstruct", "scalar"},
    "numpy._core.multiarray": {"_reconstruct", "scalar"},
    "numpy._core.numeric": {"_frombuffer"},
    "numpy.core.numeric": {"_frombuffer"},
    "numpy.random._pickle": {"*"},
    "numpy.random.bit_generator": {"__pyx_unpickle_SeedSequence", "SeedSequence"},
    "numpy.random._pcg64": {"PCG64"},
    "numpy.random._generator": {"Generator"},
    "gymnasium.spaces.box": {"Box"},
    "gymnasium.spaces.dict": {"Dict"},
    "gymnasium.spaces.discrete": {"Discrete"},
    "gymnasium.spaces.multi_binary": {"MultiBinary"},
    "gymnasium.spaces.multi_discrete": {"MultiDiscrete"},
    "collections": {"OrderedDict"},
    "builtins": {"slice", "frozenset", "set", "tuple", "list", "dict"},
}


class StatisticsUnpickler(pickle.Unpickler):
    """An unpickler that resolves only :data:`ALLOWED_GLOBALS` and refuses any other function or class by name."""

    def find_class(self, module: str, name: str) -> Any:
        allowed = ALLOWED_GLOBALS.get(module, set())
        if name in allowed or "*" in allowed:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(
            f"the pickle asks for {module}.{name}, which a VecNormalize's statistics never hold: it was not written by "
            "rl_zoo3 for this run, so it is not read"
        )


def load_vecnormalize(path: str | pathlib.Path) -> Any:
    """
    :param path: rl_zoo3's ``vecnormalize.pkl``
    :return: The VecNormalize (without its env), set to evaluation (its statistics frozen)
    :raises pickle.UnpicklingError: If the file refers to anything but what a VecNormalize pickle holds
    """
    data = pathlib.Path(path).read_bytes()
    normalizer = StatisticsUnpickler(io.BytesIO(data)).load()
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(normalizer, VecNormalize):
        raise pickle.UnpicklingError(f"{path} holds a {type(normalizer).__name__}, not rl_zoo3's VecNormalize")
    normalizer.training = False
    return normalizer
