"""The paper's comparison in simulation as a grid of runs: methods × tasks × seeds × copilot profiles, each run through
the rl-zoo launcher (``python -m sb3_silri.zoo train``), then the trained policy's robustness trials
(``benchmarks/run_grid.py`` is its command line).

One JSON per run: every episode's autonomous success, intervention ratio, length, env steps, wall-clock and λ mean
(the HILMetricsCallback CSV), the success over copilot-free trials with and without the object disturbance, and the
updates the run received. A run whose JSON exists is skipped, so an interrupted grid resumes where it stopped.
"""

import glob
import json
import os
import pathlib
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

from sb3_silri.analysis.metrics import find_runs, read_metrics
from sb3_silri.silri.presets import PRINTED_PIECES, SILRI_PRESETS

#: The baselines beside SiLRI (zoo algorithm names); "tqc" is the pure-RL reference (TQC + HER, no human) with
#: rl-zoo's published hyperparameters, "tqc_small" the same at the HIL methods' size (zoo_configs/tqc_her_small.yml).
BASELINES = ("hil_serl", "hg_dagger", "conrft", "tqc", "tqc_small")
#: Every method of the comparison, as the zoo launcher names it: SiLRI, each of its presets (``silri_<preset>``), the
#: "w/o RL" ablation, the baselines, and issue 12's isolation runs, SiLRI as released with one of the paper's printed
#: choices put back (``silri_released-<piece>``, :data:`~sb3_silri.silri.presets.PRINTED_PIECES`). Every SiLRI
#: setting comes from the preset table: no variant is written here.
METHODS = (
    "silri",
    *(f"silri_{name}" for name in SILRI_PRESETS),
    "silri_no_rl",
    *BASELINES,
    *(f"silri_released-{piece}" for piece in PRINTED_PIECES),
)
NO_HUMAN = frozenset({"tqc", "tqc_small"})
#: silri_envs' Fetch tasks (the object disturbance exists only for them, also as <task>Image and <task>Features);
#: "PandaPickCube" is gym-hil's (needs the gym-hil extra).
FETCH_TASKS = ("FetchReach", "FetchPush", "FetchPickAndPlace")


@dataclass(frozen=True)
class Run:
    """One cell of the grid."""

    method: str
    task: str
    profile: str
    seed: int
    budget: int

    @property
    def name(self) -> str:
        """The run's folder and result name, ``<method>__<task>__<profile>__seed<seed>`` (read back by :meth:`parse`)."""
        return f"{self.method}__{self.task}__{self.profile}__seed{self.seed}"

    @classmethod
    def parse(cls, name: str, budget: int = 0) -> "Run":
        """
        :param name: A run name (:attr:`name`), or a path whose last part is one
        :param budget: The run's budget (not part of its name)
        :return: The run
        :raises ValueError: If ``name`` is not a run name
        """
        parts = pathlib.Path(name).name.split("__")
        if len(parts) != 4 or not parts[3].startswith("seed") or not parts[3][4:].isdigit():
            raise ValueError(f"{name!r} is not a grid run name (<method>__<task>__<profile>__seed<n>)")
        return cls(parts[0], parts[1], parts[2], int(parts[3][4:]), budget)


def grid(methods: list[str], tasks: list[str], profiles: list[str], seeds: list[int], budget: int) -> list[Run]:
    runs = []
    for task in tasks:
        for method in methods:
            for profile in ["none"] if method in NO_HUMAN else profiles:
                runs.extend(Run(method, task, profile, seed, budget) for seed in seeds)
    return runs


def train_command(
    run: Run,
    folder: pathlib.Path,
    extra_params: list[str],
    extra_callbacks: list[Any] | None = None,
    params: list[str] | None = None,
) -> list[str]:
    """
    :param run: The grid cell
    :param folder: The run's folder (logs, TensorBoard)
    :param extra_params: ConRFT's -params, if any
    :param extra_callbacks: Callbacks (rl_zoo3's form: a name, or {name: kwargs}) the run gets beside its config's
    :param params: ``key:value`` hyperparameters every run of the grid gets (e.g. ``gradient_steps:8``)
    :return: The rl-zoo training command
    """
    if run.method in NO_HUMAN:
        env_kwargs = ["copilot_profile:None", "reward_mode:'env'"]
    else:
        env_kwargs = [f"copilot_profile:'{run.profile}'", "gating:'sop'"]
    command = [
        sys.executable,
        "-m",
        "sb3_silri.zoo",
        "train",
        "--algo",
        run.method,
        "--env",
        f"silri/{run.task}-v0",
        "--seed",
        str(run.seed),
        "-n",
        str(run.budget),
        "--num-threads",
        "1",
        "--eval-freq",
        "-1",
        "-f",
        str(folder / "logs"),
        "--tensorboard-log",
        str(folder / "tb"),
        "--env-kwargs",
        *env_kwargs,
    ]
    if run.method == "conrft" and extra_params:
        command += ["-params", *extra_params]
    elif run.method == "conrft":
        # ConRFT's offline stage scaled to the grid's budget (at most its config's 2,000 steps).
        command += ["-params", f"offline_steps:{min(2_000, max(100, run.budget // 5))}"]
    from sb3_silri.zoo.arguments import with_hyperparameter

    for entry in params or []:
        command = with_hyperparameter(command, entry)
    if extra_callbacks:
        from sb3_silri.zoo.config import config_callbacks, default_config

        # rl_zoo3's -params replaces the config's callback list: repeat the configured ones (metrics, demonstrations).
        callbacks = [*config_callbacks(default_config(run.method), f"silri/{run.task}-v0"), *extra_callbacks]
        command = with_hyperparameter(command, f"callback:{callbacks!r}")
    return command


def read_episodes(folder: pathlib.Path) -> list[dict]:
    """:return: The per-episode rows of the one run in ``folder`` (a resumed run's CSV supersedes its past)"""
    (path,) = find_runs([folder / "tb"])
    return read_metrics(path)


def robustness(run: Run, folder: pathlib.Path, trials: int) -> tuple[dict[str, float | None], dict[str, float]]:
    """
    :return: Success of the trained policy over ``trials`` copilot-free episodes, with and without the disturbance
        (None where the task has none); and the compute the run received (critic and actor updates, pre-training
        updates, learner seconds)
    """
    import gymnasium as gym
    import torch as th

    import silri_envs  # noqa: F401
    from sb3_silri.zoo.algorithms import ALGORITHMS
    from silri_envs.evaluation import success_rate

    th.set_num_threads(1)
    model_path = next(p for p in glob.glob(str(folder / "logs" / "**" / "*.zip"), recursive=True) if "best" not in p)
    from sb3_silri.common.safe_load import load_weights_only

    # Read without unpickling: a run folder is a user's, and SB3's loader would run what a crafted zip names.
    if run.method in NO_HUMAN:
        from sb3_contrib import TQC

        env = gym.make(f"silri/{run.task}-v0", copilot_profile=None, reward_mode="env")
        model = load_weights_only(TQC, model_path, env)
        # One critic and one actor step per gradient step; SB3 does not time its learner.
        counts = {"critic_updates": model._n_updates, "actor_updates": model._n_updates, "pretrain_updates": 0}
    else:
        model = load_weights_only(ALGORITHMS[run.method], model_path, gym.make(f"silri/{run.task}-v0", copilot_profile=None))
        counts = model.update_counts
    statistics = glob.glob(str(folder / "logs" / "**" / "vecnormalize.pkl"), recursive=True)
    normalize_obs = None
    if statistics:
        from sb3_silri.common.safe_pickle import load_vecnormalize

        normalize_obs = load_vecnormalize(statistics[0]).normalize_obs
    results: dict[str, float | None] = {"with_disturbance": None}
    # The object disturbance exists for the Fetch tasks; gym-hil's tasks get the undisturbed trials only.
    for label, disturbance in (("without_disturbance", False), ("with_disturbance", True)):
        if disturbance and run.task.removesuffix("Image").removesuffix("Features") not in FETCH_TASKS:
            continue
        kwargs = {"disturbance": True} if disturbance else {}
        env = gym.make(f"silri/{run.task}-v0", copilot_profile=None, copilot_seed=run.seed, **kwargs)
        results[label] = success_rate(model, env, trials, seed=100_000, normalize_obs=normalize_obs)
    return results, counts


def execute(
    run: Run,
    output: pathlib.Path,
    trials: int,
    extra_params: list[str],
    extra_callbacks: list[Any] | None = None,
    params: list[str] | None = None,
) -> str:
    result_path = output / f"{run.name}.json"
    if result_path.exists():
        return f"skip {run.name} (done)"
    folder = (output / "runs" / run.name).resolve()
    command = train_command(run, folder, extra_params, extra_callbacks, params)
    started = time.perf_counter()
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "train.log", "w") as log:
        # In the run's folder, not the repository root: there "import sb3_silri" would find the source tree
        # (whose zoo_configs live outside the package) instead of the installed package.
        completed = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=folder, check=False)
    if completed.returncode != 0:
        return f"FAILED {run.name} (exit {completed.returncode}, see {folder / 'train.log'})"
    wall_clock = time.perf_counter() - started
    trial_results, counts = robustness(run, folder, trials)
    result = {
        **asdict(run),
        "command": " ".join(command[1:]),
        "wall_clock_s": wall_clock,
        "episodes": read_episodes(folder),
        "robustness": trial_results,
        "trials": trials,
        "updates": counts,
    }
    partial = result_path.with_suffix(".json.partial")
    partial.write_text(json.dumps(result))
    os.replace(partial, result_path)
    return f"done {run.name} in {wall_clock:.0f} s, robustness {result['robustness']}"
