"""The algorithms the zoo launcher knows by name, and rl_zoo3's own ones it runs with a config of ours."""

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_silri.conrft import ConRFT
from sb3_silri.hg_dagger import HGDAgger
from sb3_silri.hil_serl import HILSERL
from sb3_silri.silri import SiLRI

#: The ablations are SiLRI with one switch set in their own zoo_configs/<name>.yml.
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    "silri": SiLRI,
    "silri_printed": SiLRI,
    "silri_released": SiLRI,
    "silri_no_bc": SiLRI,
    "silri_no_rl": SiLRI,
    "silri_constant_lambda": SiLRI,
    "silri_standardized": SiLRI,
    "silri_standardized_dual_ascent": SiLRI,
    "silri_spread_dual_ascent": SiLRI,
    "hg_dagger": HGDAgger,
    "hil_serl": HILSERL,
    "conrft": ConRFT,
}
#: rl_zoo3's own algorithms with a config of ours for the silri/ tasks (the pure-RL reference): our name →
#: (rl_zoo3's algorithm, our config). "tqc" is rl-zoo's published TQC + HER; "tqc_small" the same algorithm at the
#: HIL methods' size (networks, batch, one update per env step), which these CPUs can run at the grid's budget.
REFERENCE_CONFIGS = {"tqc": ("tqc", "tqc_her"), "tqc_small": ("tqc", "tqc_her_small")}
