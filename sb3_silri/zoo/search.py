"""Optuna search spaces of this package's algorithms for rl_zoo3's ``-optimize``, and their registration."""

from typing import Any

from sb3_silri.zoo.algorithms import ALGORITHMS


def sample_silri_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna search space for SiLRI (``-optimize``): TD3's shared knobs plus λ's learning rate, the
    constraint's tightness κ (as a multiple of the action dimension) and relaxation c, and β's pre-training.

    :param trial: Optuna trial
    :param n_actions: Action dimension
    :param n_envs: Number of envs (unused)
    :param additional_args: rl_zoo3's extra sampler arguments (unused)
    :return: Constructor arguments
    """
    sampled = {
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.005, 0.1, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 3e-5, 1e-3, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 6, 9),
        "tau": trial.suggest_float("tau", 0.001, 0.02, log=True),
        "net_arch": trial.suggest_categorical("net_arch", ["medium", "big", "large"]),
        "lagrange_learning_rate": trial.suggest_float("lagrange_learning_rate", 1e-6, 1e-3, log=True),
        "kappa": n_actions * trial.suggest_float("kappa_per_action", 0.25, 2.0),
        "relaxation": trial.suggest_float("constraint_relaxation", 0.01, 0.5, log=True),
        "pretrain_steps": trial.suggest_categorical("behavior_pretrain_steps", [500, 2000, 4000]),
    }
    trial.set_user_attr("kappa", sampled["kappa"])
    return convert_sampled_params(sampled)


def sample_hg_dagger_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna search space for HG-DAgger: learning rate, behavior-cloning batch and network size.

    :param trial: Optuna trial
    :param n_actions: Action dimension (unused)
    :param n_envs: Number of envs (unused)
    :param additional_args: rl_zoo3's extra sampler arguments (unused)
    :return: Constructor arguments
    """
    return convert_sampled_params(
        {
            "one_minus_gamma": 0.03,
            "learning_rate": trial.suggest_float("learning_rate", 3e-5, 1e-3, log=True),
            "batch_size_pow": trial.suggest_int("batch_size_pow", 6, 9),
            "net_arch": trial.suggest_categorical("net_arch", ["medium", "big", "large"]),
        }
    )


def convert_sampled_params(params: dict[str, Any]) -> dict[str, Any]:
    """
    rl_zoo3's off-policy conversion (γ, batch size, network), with the λ learning rate moved into the
    policy's arguments and the D_I batch following the D_R batch.

    :param params: Sampled hyperparameters
    :return: Constructor arguments
    """
    from rl_zoo3.hyperparams_opt import convert_offpolicy_params

    params = dict(params)
    lagrange_learning_rate = params.pop("lagrange_learning_rate", None)
    constraint_kwargs = {key: params.pop(key) for key in ("kappa", "relaxation") if key in params}
    behavior_kwargs = {key: params.pop(key) for key in ("pretrain_steps",) if key in params}
    hyperparams = convert_offpolicy_params(params)
    if constraint_kwargs:
        hyperparams["constraint_kwargs"] = constraint_kwargs
    if behavior_kwargs:
        hyperparams["behavior_kwargs"] = behavior_kwargs
    if "batch_size" in hyperparams:
        hyperparams["intervention_batch_size"] = hyperparams["batch_size"]
    if lagrange_learning_rate is not None:
        hyperparams["policy_kwargs"]["lagrange_learning_rate"] = lagrange_learning_rate
    return hyperparams


SAMPLERS = {"silri": sample_silri_params, "hg_dagger": sample_hg_dagger_params}


def register_algorithms() -> None:
    """Add this package's algorithms, and their Optuna search spaces, to rl_zoo3's registries."""
    from rl_zoo3 import hyperparams_opt, utils

    utils.ALGOS.update(ALGORITHMS)
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    hyperparams_opt.HYPERPARAMS_CONVERTER.update({name: convert_sampled_params for name in SAMPLERS})
