"""Run rl-zoo3's own ``train``, ``enjoy`` and ``record_video`` with this package's algorithms and tasks.

    sb3-silri-zoo train --algo silri --env silri/FetchReach-v0 --tensorboard-log runs/tb -f runs/logs
    python -m sb3_silri.zoo enjoy --algo silri --env silri/FetchReach-v0 -f runs/logs --no-render -n 500

rl_zoo3 has no plugin hook for algorithms: the launcher adds ours to ``rl_zoo3.utils.ALGOS`` (the dict that
every rl_zoo3 entry point reads), imports ``silri_envs`` so that the ``silri/`` ids exist, points
``--conf-file`` at this package's ``zoo_configs/<algo>.yml`` unless one is given, and, for the tasks of
``silri_envs``, makes evaluation episodes copilot-free. Every other rl_zoo3 option works as documented.
"""

import importlib.resources
import runpy
import sys

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_silri.silri import SiLRI

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"silri": SiLRI}
COMMANDS = {"train": "rl_zoo3.train", "enjoy": "rl_zoo3.enjoy", "record_video": "rl_zoo3.record_video"}


def register_algorithms() -> None:
    """Add this package's algorithms to rl_zoo3's registry."""
    from rl_zoo3 import utils

    utils.ALGOS.update(ALGORITHMS)


def default_config(algo: str) -> str:
    """
    :param algo: Algorithm name
    :return: Path of this package's rl-zoo hyperparameter file for it
    """
    return str(importlib.resources.files("sb3_silri.zoo_configs") / f"{algo}.yml")


def _value_of(argv: list[str], *flags: str) -> str | None:
    for index, token in enumerate(argv):
        for flag in flags:
            if token == flag and index + 1 < len(argv):
                return argv[index + 1]
            if token.startswith(flag + "="):
                return token.split("=", 1)[1]
    return None


def prepare_arguments(command: str, argv: list[str]) -> list[str]:
    """
    :param command: "train", "enjoy" or "record_video"
    :param argv: The rl_zoo3 arguments
    :return: The arguments completed with our defaults
    """
    argv = list(argv)
    algo = _value_of(argv, "--algo")
    env_id = _value_of(argv, "--env") or ""
    if command == "train" and algo in ALGORITHMS and _value_of(argv, "--conf-file", "-conf") is None:
        argv += ["--conf-file", default_config(algo)]
    if command == "train" and env_id.startswith("silri/") and _value_of(argv, "--eval-env-kwargs") is None:
        argv += ["--eval-env-kwargs", "copilot_profile:None"]
    if command in ("enjoy", "record_video") and env_id.startswith("silri/") and _value_of(argv, "--env-kwargs") is None:
        argv += ["--env-kwargs", "copilot_profile:None"]
    return argv


def main(argv: list[str] | None = None) -> None:
    """
    :param argv: ``[command, *rl_zoo3 arguments]``; ``sys.argv[1:]`` when None
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in COMMANDS:
        print(f"usage: sb3-silri-zoo {{{','.join(COMMANDS)}}} [rl_zoo3 options]  (see: sb3-silri-zoo train --help)")
        raise SystemExit(2)
    command, rest = argv[0], argv[1:]
    import silri_envs  # noqa: F401  (registers the silri/ ids)

    register_algorithms()
    sys.argv = [f"sb3-silri-zoo {command}", *prepare_arguments(command, rest)]
    # train and enjoy are functions; record_video is a script: run it as its own __main__.
    runpy.run_module(COMMANDS[command], run_name="__main__")


if __name__ == "__main__":
    main()
