"""Fixed-seed learner traces of every SiLRI preset, as the package ran them before issue 28 moved the constraint and
λ's update into ``sb3_silri.silri.constraints`` and the variants into one table of presets.

``preset_traces.json`` beside this file was written by the package at commit c40f29b, each preset spelled with the
arguments of that time (:data:`BEFORE`), with this script run against that tree:

    git worktree add /tmp/before-presets c40f29b
    PYTHONPATH=/tmp/before-presets:/tmp/before-presets/envs python tests/data/make_preset_traces.py

The ``released`` and ``no_rl`` traces were recorded again from :data:`AFTER` on the package when the paper's
constraint got one formula for its slack, d − (κσ̄β + c) (issue 40; the λ loss had used d − κσ̄β − c, one rounding
apart). The other presets' traces are c40f29b's, unchanged.

``test_presets.py`` runs :data:`AFTER` on the current package and compares (bit-identically on the machine that wrote
the file, see ``make_learner_traces.py``).
"""

import pathlib
from typing import Any

from make_learner_traces import trace_model, write_traces

_DUAL_ASCENT = dict(
    lagrange_update="dual_ascent",
    lagrange_step_size=0.01,
    lagrange_floor=1e-3,
    lagrange_ceiling=10.0,
    constraint_quantile=0.9,
    policy_kwargs=dict(lagrange_learning_rate=3e-4),
)
#: Each preset as the zoo configs and the grid spelled it at c40f29b (zoo_configs/silri_<name>.yml over silri.yml).
BEFORE: dict[str, tuple[str, dict[str, Any]]] = {
    "released": ("SiLRI", {}),
    "printed": ("SiLRI", {"preset": "printed"}),
    "no_bc": ("SiLRI", {"bc_term": False}),
    "no_imitation": ("SiLRI", {"bc_term": False, "actor_pretrain_steps": 0}),
    "no_rl": ("SiLRI", {"rl_term": False}),
    "constant_lambda": ("SiLRI", {"fixed_lambda": 0.5}),
    "standardized": ("SiLRI", {"constraint_distance": "standardized", "constraint_quantile": 0.9}),
    "standardized_dual_ascent": ("SiLRI", {"constraint_distance": "standardized", **_DUAL_ASCENT}),
    "spread_dual_ascent": ("SiLRI", {"constraint_distance": "spread", **_DUAL_ASCENT}),
    "spread_dual_ascent_bounded": ("SiLRI", {"constraint_distance": "spread", "lagrange_step_bound": 1.0, **_DUAL_ASCENT}),
    "spread_dual_ascent_proportional": (
        "SiLRI",
        {"constraint_distance": "spread", "lagrange_proportional_gain": 1.0, **_DUAL_ASCENT},
    ),
}
#: The same settings now: a preset of ``SILRI_PRESETS``, or the "w/o RL" class.
AFTER: dict[str, tuple[str, dict[str, Any]]] = {
    name: ("SiLRIWithoutRL", {}) if name == "no_rl" else ("SiLRI", {"preset": name}) for name in BEFORE
}


def main() -> None:
    write_traces(pathlib.Path(__file__).with_name("preset_traces.json"), {name: trace_model(*BEFORE[name]) for name in BEFORE})


if __name__ == "__main__":
    main()
