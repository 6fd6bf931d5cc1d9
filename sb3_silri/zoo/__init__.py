"""Run rl-zoo3's own ``train``, ``enjoy`` and ``record_video`` with this package's algorithms and tasks.

    sb3-silri-zoo train --algo silri --env silri/FetchReach-v0 --tensorboard-log runs/tb -f runs/logs
    python -m sb3_silri.zoo enjoy --algo silri --env silri/FetchReach-v0 -f runs/logs --no-render -n 500

rl_zoo3 has no plugin hook for algorithms: the launcher adds ours to ``rl_zoo3.utils.ALGOS`` (the dict that
every rl_zoo3 entry point reads), imports ``silri_envs`` so that the ``silri/`` ids exist, points
``--conf-file`` at this package's ``zoo_configs/<algo>.yml`` unless one is given, and, for the tasks of
``silri_envs``, makes evaluation episodes copilot-free. Every other rl_zoo3 option works as documented.
"""

from sb3_silri.zoo.algorithms import ALGORITHMS, REFERENCE_CONFIGS
from sb3_silri.zoo.arguments import prepare_arguments
from sb3_silri.zoo.config import ZOO_ONLY_KEYS, config_callbacks, default_config, read_config
from sb3_silri.zoo.launcher import COMMANDS, main
from sb3_silri.zoo.search import SAMPLERS, convert_sampled_params, register_algorithms

__all__ = [
    "ALGORITHMS",
    "COMMANDS",
    "REFERENCE_CONFIGS",
    "SAMPLERS",
    "ZOO_ONLY_KEYS",
    "config_callbacks",
    "convert_sampled_params",
    "default_config",
    "main",
    "prepare_arguments",
    "read_config",
    "register_algorithms",
]
