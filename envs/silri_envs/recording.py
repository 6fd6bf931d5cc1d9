"""The former name of :mod:`silri_envs.episodes` (renamed so that it no longer pairs with the
``record`` command); importing from here still works and says so."""

import warnings
from typing import Any

import silri_envs.episodes as _renamed


def __getattr__(name: str) -> Any:
    warnings.warn(
        f"silri_envs.recording is now silri_envs.episodes: import {name} from there", DeprecationWarning, stacklevel=2
    )
    return getattr(_renamed, name)
