"""Load a saved model's weights without unpickling anything the file holds.

SB3's ``load`` reads a model zip's settings with cloudpickle wherever they are not plain JSON (the spaces, the
schedules, a ``policy_kwargs`` that names a class), and a crafted zip runs any command that way. Code that opens a
model a user points it at (the analysis of a run folder, a benchmark) uses :func:`load_weights_only` instead: the model
is built on the caller's env from the zip's plain JSON settings, the classes its ``policy_kwargs`` names are taken only
from the packages a model of this library uses (by name, never unpickled), and the weights are read as state dicts
with ``torch.load(weights_only=True)``.
"""

import inspect
import json
import os
import zipfile
from typing import Any

import gymnasium as gym

#: Packages whose classes a saved ``policy_kwargs`` may name (activations, optimizers, feature extractors).
CLASS_PACKAGES = ("torch.nn.", "torch.optim.", "stable_baselines3.", "sb3_contrib.", "sb3_silri.")

#: Constructor arguments not taken from the file: the env and device are the caller's, the buffers are not loaded.
NOT_FROM_THE_FILE = {
    "policy",
    "env",
    "device",
    "_init_setup_model",
    "tensorboard_log",
    "demonstrations",
    "seed",
    "replay_buffer_kwargs",
}


def _class_named(text: str, where: str) -> type:
    """The class ``"<class 'module.Name'>"`` names, when it lives in one of :data:`CLASS_PACKAGES`."""
    import importlib

    qualified = text.removeprefix("<class '").removesuffix("'>")
    module, _, name = qualified.rpartition(".")
    if not (text.startswith("<class '") and module.startswith(CLASS_PACKAGES) and name.isidentifier()):
        raise ValueError(
            f"{where} names {text!r}, not a class of {', '.join(p.rstrip('.') for p in CLASS_PACKAGES)}: it is not loaded "
            "without pickle; load it with SB3's .load() only if you made the file"
        )
    found = getattr(importlib.import_module(module), name, None)
    if not isinstance(found, type):
        raise ValueError(f"{where} names {text!r}, which is not a class: the file is damaged or was not written by SB3")
    return found


def _policy_kwargs(entry: Any, where: str) -> dict[str, Any]:
    """SB3 stores a ``policy_kwargs`` that names a class pickled, with each item's JSON value or ``str()`` beside it."""
    if not isinstance(entry, dict):
        return {}
    if ":serialized:" not in entry:
        return dict(entry)
    kwargs = {}
    for key, value in entry.items():
        if key in (":type:", ":serialized:"):
            continue
        kwargs[key] = _class_named(value, f"{where} policy_kwargs[{key!r}]") if _names_a_class(value) else value
    return kwargs


def _names_a_class(value: Any) -> bool:
    return isinstance(value, str) and value.startswith("<class '") and value.endswith("'>")


def read_settings(path: str | os.PathLike) -> dict[str, Any]:
    """
    :param path: A model zip SB3's ``save`` wrote
    :return: Its ``data`` entries that are plain JSON (pickled entries left out, ``policy_kwargs`` read by name)
    :raises ValueError: If the file is no model zip, naming the file
    """
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path} is not a model SB3 saved ({type(error).__name__}: {error}): give the run's .zip") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} is not a model SB3 saved (its data is not a JSON object): give the run's .zip")
    settings = {key: value for key, value in data.items() if not (isinstance(value, dict) and ":serialized:" in value)}
    settings["policy_kwargs"] = _policy_kwargs(data.get("policy_kwargs"), str(path))
    return settings


def load_weights_only(algorithm: type, path: str | os.PathLike, env: gym.Env, device: str = "cpu", **kwargs: Any) -> Any:
    """
    :param algorithm: The model's class (SiLRI, HILSERL, TQC, ...)
    :param path: The model zip
    :param env: An env with the spaces the model was trained on (the task's, without VecNormalize)
    :param device: Where the networks go
    :param kwargs: Constructor arguments that override the file's (e.g. ``replay_buffer_class`` for HER)
    :return: The model with the file's weights and counters, and buffers of one transition (none are loaded)
    :raises ValueError: If the file is not a model zip, or names a class outside :data:`CLASS_PACKAGES`
    """
    settings = read_settings(path)
    parameters = inspect.signature(algorithm.__init__).parameters
    arguments = {key: settings[key] for key in parameters if key in settings and key not in NOT_FROM_THE_FILE}
    for size in ("buffer_size", "intervention_buffer_size"):
        if size in parameters:
            arguments[size] = 1
    arguments["learning_starts"] = 0 if "learning_starts" in parameters else arguments.get("learning_starts")
    arguments = {key: value for key, value in arguments.items() if value is not None or key in kwargs}
    policy = "MultiInputPolicy" if isinstance(env.observation_space, gym.spaces.Dict) else "MlpPolicy"
    model = algorithm(policy, env, device=device, **{**arguments, **kwargs})
    # SB3's set_parameters reads only the .pth files, with torch.load(weights_only=True), and never the pickled data.
    try:
        model.set_parameters(str(path), exact_match=True, device=device)
    except (RuntimeError, ValueError, KeyError) as error:
        first = str(error).strip().splitlines()[0]
        raise ValueError(
            f"{path}: its weights do not fit a {algorithm.__name__} built from its settings on this env ({first}): give "
            "the env the model was trained on, or the model's own class"
        ) from None
    for key, value in settings.items():
        # The counters a model keeps beside its weights (num_timesteps, _n_updates, the β schedule's, ...).
        if key not in parameters and isinstance(value, int | float | bool | str) and hasattr(model, key):
            setattr(model, key, value)
    return model
