"""The algorithms the zoo launcher knows by name, and rl_zoo3's own ones it runs with a config of ours."""

from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_silri.conrft import ConRFT
from sb3_silri.hg_dagger import HGDAgger
from sb3_silri.hil_serl import HILSERL
from sb3_silri.silri import SILRI_PRESETS, SiLRI, SiLRIWithoutRL, preset
from sb3_silri.silri.presets import PRINTED_PIECES, merged


def preset_algorithm(name: str, piece: str | None = None) -> type[SiLRI]:
    """
    :param name: A key of :data:`~sb3_silri.silri.presets.SILRI_PRESETS`
    :param piece: A key of :data:`~sb3_silri.silri.presets.PRINTED_PIECES` set over the preset (issue 12's
        isolation runs, ``silri_released-<piece>``); None: the preset alone
    :return: SiLRI with the preset's (and piece's) arguments under the caller's (``policy_kwargs``,
        ``constraint_kwargs`` and ``behavior_kwargs`` merged key by key): what rl_zoo3 builds for
        ``--algo silri_<name>`` (``--preset <name>``) or ``--algo silri_<name>-<piece>``
    """
    setting = PRINTED_PIECES[piece] if piece is not None else {}

    def __init__(self: SiLRI, policy: Any, env: Any, **kwargs: Any) -> None:
        SiLRI.__init__(self, policy, env, **preset(name, **merged(setting, kwargs)))

    label = name if piece is None else f"{name}-{piece}"
    doc = f"SiLRI with the preset {label!r} (:data:`~sb3_silri.silri.presets.SILRI_PRESETS`); every argument is SiLRI's."
    return type(f"SiLRI_{label}", (SiLRI,), {"__init__": __init__, "__doc__": doc, "__module__": __name__})


#: Every SiLRI preset as ``silri_<preset>`` (its config is silri.yml), SiLRI as released with each of the paper's
#: printed choices put back (``silri_released-<piece>``), the "w/o RL" ablation, and the baselines.
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    "silri": SiLRI,
    **{f"silri_{name}": preset_algorithm(name) for name in SILRI_PRESETS},
    **{f"silri_released-{piece}": preset_algorithm("released", piece) for piece in PRINTED_PIECES},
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
