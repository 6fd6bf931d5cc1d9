"""The algorithms the zoo launcher knows by name, and rl_zoo3's own ones it runs with a config of ours."""

from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_silri.conrft import ConRFT
from sb3_silri.hg_dagger import HGDAgger
from sb3_silri.hil_serl import HILSERL
from sb3_silri.silri import SILRI_PRESETS, SiLRI, SiLRIWithoutRL, preset


def preset_algorithm(name: str) -> type[SiLRI]:
    """
    :param name: A key of :data:`~sb3_silri.silri.presets.SILRI_PRESETS`
    :return: SiLRI with the preset's arguments under the caller's (``policy_kwargs``, ``constraint_kwargs`` and
        ``behavior_kwargs`` merged key by key): what rl_zoo3 builds for ``--algo silri_<name>`` (``--preset <name>``)
    """

    def __init__(self: SiLRI, policy: Any, env: Any, **kwargs: Any) -> None:
        SiLRI.__init__(self, policy, env, **preset(name, **kwargs))

    doc = f"SiLRI with the preset {name!r} (:data:`~sb3_silri.silri.presets.SILRI_PRESETS`); every argument is SiLRI's."
    return type(f"SiLRI_{name}", (SiLRI,), {"__init__": __init__, "__doc__": doc, "__module__": __name__})


#: Every SiLRI preset as ``silri_<preset>`` (its config is silri.yml), the "w/o RL" ablation, and the baselines.
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    "silri": SiLRI,
    **{f"silri_{name}": preset_algorithm(name) for name in SILRI_PRESETS},
    "silri_no_rl": SiLRIWithoutRL,
    "hg_dagger": HGDAgger,
    "hil_serl": HILSERL,
    "conrft": ConRFT,
}
#: The zoo config file of each algorithm (zoo_configs/<name>.yml), where it is not the algorithm's own name.
CONFIG_NAMES: dict[str, str] = {algo: "silri" for algo in ALGORITHMS if algo.startswith("silri_")}
#: rl_zoo3's own algorithms with a config of ours for the silri/ tasks (the pure-RL reference): our name →
#: (rl_zoo3's algorithm, our config). "tqc" is rl-zoo's published TQC + HER; "tqc_small" the same algorithm at the
#: HIL methods' size (networks, batch, one update per env step), which these CPUs can run at the grid's budget.
REFERENCE_CONFIGS = {"tqc": ("tqc", "tqc_her"), "tqc_small": ("tqc", "tqc_her_small")}
