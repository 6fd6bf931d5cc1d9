"""The former name of :mod:`silri_envs.robots.arm_tasks` (renamed apart from the Fetch
tasks); importing from here still works and says so."""

import warnings
from typing import Any

import silri_envs.robots.arm_tasks as _renamed


def __getattr__(name: str) -> Any:
    warnings.warn(
        f"silri_envs.robots.tasks is now silri_envs.robots.arm_tasks: import {name} from there",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(_renamed, name)
