"""Run rl-zoo3's own ``train``, ``enjoy`` and ``record_video`` with this package's algorithms and tasks.

    sb3-silri-zoo train --algo silri --env silri/FetchReach-v0 --tensorboard-log runs/tb -f runs/logs
    python -m sb3_silri.zoo enjoy --algo silri --env silri/FetchReach-v0 -f runs/logs --no-render -n 500

rl_zoo3 has no plugin hook for algorithms: the launcher adds ours to ``rl_zoo3.utils.ALGOS`` (the dict that
every rl_zoo3 entry point reads), imports ``silri_envs`` so that the ``silri/`` ids exist, points
``--conf-file`` at this package's ``zoo_configs/<algo>.yml`` unless one is given, and, for the tasks of
``silri_envs``, makes evaluation episodes copilot-free. Every other rl_zoo3 option works as documented.
"""

import ast
import importlib.resources
import os
import pathlib
import runpy
import sys
import time
from typing import Any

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
    "hg_dagger": HGDAgger,
    "hil_serl": HILSERL,
    "conrft": ConRFT,
}
#: rl_zoo3's own algorithms with a config of ours for the silri/ tasks (the pure-RL reference): our name →
#: (rl_zoo3's algorithm, our config). "tqc" is rl-zoo's published TQC + HER; "tqc_small" the same algorithm at the
#: HIL methods' size (networks, batch, one update per env step), which these CPUs can run at the grid's budget.
REFERENCE_CONFIGS = {"tqc": ("tqc", "tqc_her"), "tqc_small": ("tqc", "tqc_her_small")}
#: The per-episode metrics callback of the configs, which ``--checkpoint-dir``'s callback replaces (it subclasses it).
METRICS_CALLBACK = "sb3_silri.common.callbacks.HILMetricsCallback"
COMMANDS = {"train": "rl_zoo3.train", "enjoy": "rl_zoo3.enjoy", "record_video": "rl_zoo3.record_video"}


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
        "constraint_relaxation": trial.suggest_float("constraint_relaxation", 0.01, 0.5, log=True),
        "behavior_pretrain_steps": trial.suggest_categorical("behavior_pretrain_steps", [500, 2000, 4000]),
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
    hyperparams = convert_offpolicy_params(params)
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


#: Zoo keys that belong to rl_zoo3's training loop, not to the model's constructor.
ZOO_ONLY_KEYS = ("n_timesteps", "env_kwargs", "callback", "env_wrapper", "frame_stack", "n_envs", "normalize")


def read_config(path: str, env_id: str) -> tuple[dict[str, Any], dict[str, Any], int, dict[str, Any] | None]:
    """
    One entry of a zoo config, for code that builds the model itself (the actor–learner split, benchmarks).

    :param path: A zoo_configs YAML file
    :param env_id: The entry to use
    :return: Model arguments (``policy_kwargs`` evaluated as rl_zoo3 does), env arguments, the step budget,
        and VecNormalize's arguments (None when the entry does not normalise)
    :raises SystemExit: If the file has no entry for ``env_id``
    """
    import torch as th
    import yaml

    with open(path) as file:
        configs = yaml.safe_load(file)
    if env_id not in configs:
        raise SystemExit(f"{path} has no entry for {env_id!r}; its entries: {sorted(k for k in configs if k != 'default')}")
    hyperparams = dict(configs[env_id])
    normalize = hyperparams.get("normalize", False)
    if isinstance(normalize, str):
        # rl_zoo3 accepts a quoted boolean or a dict literal here.
        word = normalize.strip().lower()
        normalize = word == "true" if word in ("true", "false") else ast.literal_eval(normalize)
    normalize = {} if normalize is True else (normalize or None)
    env_kwargs = dict(hyperparams.get("env_kwargs") or {})
    budget = int(float(hyperparams.get("n_timesteps", 1e5)))
    model_kwargs = {key: value for key, value in hyperparams.items() if key not in ZOO_ONLY_KEYS}
    if isinstance(model_kwargs.get("policy_kwargs"), str):
        # rl_zoo3 evaluates this string too; the same names are available here.
        model_kwargs["policy_kwargs"] = eval(model_kwargs["policy_kwargs"], {"dict": dict, "nn": th.nn})
    return model_kwargs, env_kwargs, budget, normalize


def default_config(algo: str) -> str:
    """
    :param algo: Algorithm name
    :return: Path of this package's rl-zoo hyperparameter file for it
    """
    try:
        folder = importlib.resources.files("sb3_silri.zoo_configs")
    except ModuleNotFoundError:
        # A source checkout ahead of the installed package on sys.path (run from the repository root):
        # there the configs sit beside the package, where pyproject.toml maps them from.
        folder = pathlib.Path(__file__).resolve().parents[1] / "zoo_configs"
    return str(folder / f"{algo}.yml")


def _value_of(argv: list[str], *flags: str) -> str | None:
    for index, token in enumerate(argv):
        for flag in flags:
            if token == flag and index + 1 < len(argv):
                return argv[index + 1]
            if token.startswith(flag + "="):
                return token.split("=", 1)[1]
    return None


def _pop_option(argv: list[str], flag: str, has_value: bool = True) -> str | None:
    if has_value:
        for index, token in enumerate(argv):
            if token.startswith(flag + "="):  # --checkpoint-freq=200
                del argv[index]
                return token.split("=", 1)[1]
    if flag not in argv:
        return None
    index = argv.index(flag)
    if not has_value:
        del argv[index]
        return "1"
    if index + 1 >= len(argv):
        raise SystemExit(f"sb3-silri-zoo: {flag} needs a value")
    value = argv[index + 1]
    del argv[index : index + 2]
    return value


def config_callbacks(conf_file: str | None, env_id: str) -> list[Any]:
    """
    :param conf_file: The zoo YAML the run uses (None: none given)
    :param env_id: Its entry
    :return: The entry's callback list as rl_zoo3 reads it (a single callback becomes a list of one)
    """
    import yaml

    if conf_file is None or not os.path.exists(conf_file) or not conf_file.endswith((".yml", ".yaml")):
        return []
    with open(conf_file) as file:
        config = yaml.safe_load(file) or {}
    entry = config.get(env_id) or {}
    if env_id in config and "n_timesteps" not in entry:
        # rl_zoo3 needs the key even when -n gives the budget, and would stop with a bare KeyError.
        raise SystemExit(
            f"sb3-silri-zoo: {conf_file}'s entry {env_id} has no n_timesteps: add e.g. `n_timesteps: !!float 2e4`"
        )
    callbacks = entry.get("callback") or []
    return list(callbacks) if isinstance(callbacks, list) else [callbacks]


def _checkpoint_arguments(argv: list[str], configured_callbacks: list[Any] | None = None) -> list[str]:
    """Turn ``--checkpoint-dir``, ``--checkpoint-freq`` and ``--resume`` into rl_zoo3's callback hyperparameter."""
    checkpoint_dir = _pop_option(argv, "--checkpoint-dir")
    frequency = _pop_option(argv, "--checkpoint-freq")
    resume = _pop_option(argv, "--resume", has_value=False) is not None
    if checkpoint_dir is None:
        if frequency is not None or resume:
            raise SystemExit("sb3-silri-zoo: --checkpoint-freq and --resume need --checkpoint-dir DIR")
        return argv
    try:
        save_freq = int(frequency or 10_000)
    except ValueError:
        raise SystemExit(f"sb3-silri-zoo: --checkpoint-freq must be a number of env steps, got {frequency!r}") from None
    # Found now, not at the first checkpoint after minutes of training.
    try:
        os.makedirs(checkpoint_dir, exist_ok=True)
        probe = os.path.join(checkpoint_dir, ".sb3-silri-write-test")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as error:
        raise SystemExit(f"sb3-silri-zoo: --checkpoint-dir {checkpoint_dir} is not writable ({error.strerror})") from None
    checkpoint_kwargs: dict[str, Any] = {"checkpoint_dir": checkpoint_dir, "save_freq": save_freq, "resume": resume}
    # rl_zoo3's -params replaces the config's callback list: keep the configured callbacks (the initial
    # demonstrations, ...) and add the checkpointing. The checkpoint callback is itself the HIL metrics callback:
    # it takes the configured one's place and arguments, or two would write every episode into the same CSV.
    kept = []
    for configured in configured_callbacks or []:
        name = configured if isinstance(configured, str) else next(iter(configured), None)
        if name == METRICS_CALLBACK:
            checkpoint_kwargs.update({} if isinstance(configured, str) else configured[name] or {})
        else:
            kept.append(configured)
    callback = {"sb3_silri.common.callbacks.HILCheckpointCallback": {**checkpoint_kwargs, "verbose": 1}}
    entry = f"callback:{[*kept, callback]!r}"
    for flag in ("-params", "--hyperparams"):
        if flag in argv:
            argv.insert(argv.index(flag) + 1, entry)
            return argv
    return [*argv, "-params", entry]


def _copilot_free_evaluation(argv: list[str]) -> list[str]:
    """
    Evaluation episodes run without the simulated human: ``copilot_profile:None`` joins the user's
    ``--eval-env-kwargs`` (rl_zoo3 would otherwise take theirs alone, and the human would drive "autonomous"
    evaluation), unless they name ``copilot_profile`` themselves.
    """
    if "--eval-env-kwargs" not in argv:
        return [*argv, "--eval-env-kwargs", "copilot_profile:None"]
    start = argv.index("--eval-env-kwargs") + 1
    end = start
    while end < len(argv) and not argv[end].startswith("-"):
        end += 1
    if any(token.startswith("copilot_profile:") for token in argv[start:end]):
        return argv
    return [*argv[:end], "copilot_profile:None", *argv[end:]]


def prepare_arguments(command: str, argv: list[str]) -> list[str]:
    """
    :param command: "train", "enjoy" or "record_video"
    :param argv: The rl_zoo3 arguments, plus ours for train: ``--checkpoint-dir DIR``, ``--checkpoint-freq N``
        (env steps) and ``--resume`` (continue from the latest checkpoint in DIR)
    :return: The arguments completed with our defaults
    """
    argv = list(argv)
    algo = _value_of(argv, "--algo")
    env_id = _value_of(argv, "--env") or ""
    if command == "train" and _value_of(argv, "--conf-file", "-conf") is None:
        if algo in ALGORITHMS:
            argv += ["--conf-file", default_config(algo)]
        elif algo in REFERENCE_CONFIGS and env_id.startswith("silri/"):
            zoo_algo, config = REFERENCE_CONFIGS[algo]
            argv = [zoo_algo if token == algo else token.replace(f"={algo}", f"={zoo_algo}") for token in argv]
            argv += ["--conf-file", default_config(config)]
    if command == "train":
        argv = _checkpoint_arguments(argv, config_callbacks(_value_of(argv, "--conf-file", "-conf"), env_id))
    if command == "train" and env_id.startswith("silri/"):
        argv = _copilot_free_evaluation(argv)
    if command in ("enjoy", "record_video") and env_id.startswith("silri/") and _value_of(argv, "--env-kwargs") is None:
        argv += ["--env-kwargs", "copilot_profile:None"]
    return argv


def _report_outputs(argv: list[str], started: float) -> None:
    """Plot this run's HIL metrics and say where the model, the TensorBoard logs and the plots are."""
    from sb3_silri.plots import plot_run, read_run

    log_folder = _value_of(argv, "--log-folder", "-f") or "logs"
    print(f"sb3-silri-zoo: model and config under {os.path.abspath(log_folder)}")
    tensorboard = _value_of(argv, "--tensorboard-log", "-tb")
    if tensorboard is None:
        return
    fresh = [path for path in pathlib.Path(tensorboard).rglob("hil_metrics.csv") if path.stat().st_mtime >= started]
    print(f"sb3-silri-zoo: TensorBoard logs in {os.path.abspath(tensorboard)} (tensorboard --logdir {tensorboard})")
    for path in fresh:
        png = plot_run(read_run(path), path.parent.name, path.with_suffix(".png"))
        print(f"sb3-silri-zoo: per-episode metrics {os.path.abspath(path)}, plots {os.path.abspath(png)}")


def main(argv: list[str] | None = None) -> None:
    """
    :param argv: ``[command, *rl_zoo3 arguments]``; ``sys.argv[1:]`` when None
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    usage = (
        f"usage: sb3-silri-zoo {{{','.join(COMMANDS)}}} [rl_zoo3 options]\n"
        "  rl_zoo3's own options: sb3-silri-zoo train --help\n"
        "  ours (train): --checkpoint-dir DIR  checkpoint model, buffers and schedule atomically into DIR\n"
        "                --checkpoint-freq N  every N env steps (default 10000)\n"
        "                --resume             continue from the latest checkpoint in DIR to the same budget\n"
        "  ours (all):   --traceback          the whole trace of an error instead of its one line"
    )
    if argv and argv[0] in ("-h", "--help"):
        print(usage)
        raise SystemExit(0)
    if not argv or argv[0] not in COMMANDS:
        print(usage, file=sys.stderr)
        raise SystemExit(2)
    command, rest = argv[0], argv[1:]
    show_traceback = _pop_option(rest, "--traceback", has_value=False) is not None
    import silri_envs  # noqa: F401  (registers the silri/ ids)

    register_algorithms()
    sys.argv = [f"sb3-silri-zoo {command}", *prepare_arguments(command, rest)]
    started = time.time()
    try:
        # train and enjoy are functions; record_video is a script: run it as its own __main__.
        runpy.run_module(COMMANDS[command], run_name="__main__")
        if command == "train":
            _report_outputs(sys.argv[1:], started)
    except Exception as error:
        if show_traceback:
            raise
        message = str(error).strip().splitlines()[0] if str(error).strip() else ""
        print(f"sb3-silri-zoo {command}: {type(error).__name__}: {message} (add --traceback for details)", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
