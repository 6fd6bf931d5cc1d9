"""The former name of :mod:`silri_envs.fetch_tasks` (renamed beside ``gym_hil_tasks``
and ``robots.arm_tasks``); importing from here still works and says so."""

import warnings
from typing import Any

import silri_envs.fetch_tasks as _renamed


def __getattr__(name: str) -> Any:
    warnings.warn(
        f"silri_envs.tasks is now silri_envs.fetch_tasks: import {name} from there", DeprecationWarning, stacklevel=2
    )
    return getattr(_renamed, name)
