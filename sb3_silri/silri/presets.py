"""SiLRI's named settings: the one table every entry point reads (``SiLRI(policy, env, **SILRI_PRESETS[name])``,
``sb3-silri-zoo train --algo silri --preset NAME``, the benchmark grid's ``silri_<name>`` methods)."""

from typing import Any

import torch as th

#: The dual-ascent variants give λ the actor's learning rate, so that its network can follow its targets.
_DUAL_ASCENT = dict(lagrange_update="dual_ascent", policy_kwargs=dict(lagrange_learning_rate=3e-4))
_DUAL_ASCENT_SETTINGS = dict(quantile=0.9, step_size=0.01, floor=1e-3, ceiling=10.0)

#: The paper as printed, one choice at a time over the released code: the preset ``printed`` is all of them, and the
#: benchmark grid's isolation runs ``silri_released-<piece>`` put back one (issue 12). Each setting is written here once.
PRINTED_PIECES: dict[str, dict[str, Any]] = {
    "targets_per_learner_step": dict(target_update="learner_step"),
    "no_actor_pretrain": dict(actor_pretrain_steps=0),
    "no_clip": dict(max_grad_norm=None),
    "plain_mlp": dict(policy_kwargs=dict(layer_norm=False, activation_fn=th.nn.ReLU)),
    "lambda_init_zero": dict(policy_kwargs=dict(lagrange_output_init="zero")),
    "behavior_batch_128": dict(behavior_kwargs=dict(batch_size=128)),
    "squared_distance": dict(constraint="squared", constraint_kwargs=dict(relaxation=0.1)),
}


def merged(*settings: dict[str, Any]) -> dict[str, Any]:
    """:return: The settings one over the other, their ``*_kwargs`` dicts merged key by key (None: nothing to add)"""
    result: dict[str, Any] = {}
    for setting in settings:
        for key, value in setting.items():
            result[key] = {**(result.get(key) or {}), **(value or {})} if key.endswith("_kwargs") else value
    return result


#: Each preset is the constructor arguments it sets over :class:`~sb3_silri.silri.silri.SiLRI`'s defaults.
#:
#: - ``released`` (the default, nothing to set): the authors' released code where the paper is silent or differs;
#: - ``printed``: the paper as printed (‖π − μβ‖², c = 0.1, targets once per learner step), every choice it leaves
#:   open as this package first made it (no actor warm start, no clipping, plain ReLU MLPs, λ's output layer at
#:   zero, β batch 128), and the released code's 2 critic steps per actor step, as every method of the benchmarks;
#: - ``no_bc``: the paper's "w/o BC" ablation, Eq. (10) without its imitation term (λ ≡ 0); β still learns and the
#:   actor's warm start stays; ``no_imitation``: no imitation term and no warm start;
#: - ``constant_lambda``: the paper's "constant λ" ablation (λ ≡ 0.5, never trained);
#: - issue 15's variants (``docs/experiments/constraint_variants.md``): ``standardized``, ``standardized_dual_ascent``,
#:   ``spread_dual_ascent`` and its ``_bounded`` and ``_proportional`` forms.
#:
#: The "w/o RL" ablation drops a term of the actor's loss and is a class: :class:`~sb3_silri.silri.ablations.SiLRIWithoutRL`.
SILRI_PRESETS: dict[str, dict[str, Any]] = {
    "released": {},
    "printed": merged(*PRINTED_PIECES.values()),
    "no_bc": dict(lagrange_update="constant", constraint_kwargs=dict(value=0.0)),
    "no_imitation": dict(lagrange_update="constant", constraint_kwargs=dict(value=0.0), actor_pretrain_steps=0),
    "constant_lambda": dict(lagrange_update="constant", constraint_kwargs=dict(value=0.5)),
    "standardized": dict(constraint="standardized", constraint_kwargs=dict(quantile=0.9)),
    "standardized_dual_ascent": dict(constraint="standardized", constraint_kwargs=_DUAL_ASCENT_SETTINGS, **_DUAL_ASCENT),
    "spread_dual_ascent": dict(constraint="spread", constraint_kwargs=_DUAL_ASCENT_SETTINGS, **_DUAL_ASCENT),
    "spread_dual_ascent_bounded": dict(
        constraint="spread", constraint_kwargs=dict(_DUAL_ASCENT_SETTINGS, step_bound=1.0), **_DUAL_ASCENT
    ),
    "spread_dual_ascent_proportional": dict(
        constraint="spread", constraint_kwargs=dict(_DUAL_ASCENT_SETTINGS, proportional_gain=1.0), **_DUAL_ASCENT
    ),
}


def preset(name: str, **overrides: Any) -> dict[str, Any]:
    """
    :param name: A key of :data:`SILRI_PRESETS`
    :param overrides: Constructor arguments over the preset's; ``policy_kwargs`` and ``constraint_kwargs`` are merged
        key by key with the preset's, not replaced
    :return: The constructor arguments (a copy)
    :raises ValueError: For an unknown name
    """
    if name not in SILRI_PRESETS:
        raise ValueError(f"no SiLRI preset {name!r}; the presets: {', '.join(SILRI_PRESETS)}")
    arguments = {key: dict(value) if isinstance(value, dict) else value for key, value in SILRI_PRESETS[name].items()}
    for key, value in overrides.items():
        if key in ("policy_kwargs", "constraint_kwargs", "behavior_kwargs") and isinstance(value, dict):
            arguments[key] = {**arguments.get(key, {}), **value}
        else:
            arguments[key] = value
    return arguments


#: The presets that are the paper's ablations of SiLRI (RQ3; its "w/o RL" drops a term and is a class); every other
#: preset is SiLRI as a whole, set one way or another.
PAPER_ABLATIONS = ("no_bc", "constant_lambda")
#: The presets the paper's headline ratio is taken for beside plain SiLRI: the paper as printed and as released.
HEADLINE_PRESETS = ("printed", "released")
