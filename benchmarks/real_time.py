"""Online training in real time: the actor–learner split on this machine, the actor at 10 Hz by the clock with the
simulated human, the learner on the split's defaults (``sb3-silri-distributed``'s learner cap unless
``--max-updates-per-transition`` says otherwise; ``none``: it runs free). One run per call; its JSON holds every
episode (seconds since online training began, env steps, the learner's update counters, autonomous success, steps the
human drove), the machine's load while it ran, and whether it counts (a run that shared the machine does not).

    python benchmarks/real_time.py --method silri --task FetchReach --seed 0 --minutes 8 \\
        --output benchmarks/results/real_time/FetchReach
    python benchmarks/real_time.py --summarize benchmarks/results/real_time/FetchReach

Nothing else may run on the machine meanwhile: no tests, no grid, no second run.
"""

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import time
from typing import Any

import numpy as np

from sb3_silri.analysis.real_time import collapsed, compare, merge_rows, summarize_run
from sb3_silri.distributed.launch import default_caps, learner_cap, split_settings
from sb3_silri.distributed.real_time import CountingLearner, EpisodeClock, MachineMonitor
from silri_envs.cli_types import keyword_value, positive_float

METHODS = ("silri", "hil_serl", "hg_dagger", "conrft")
NAMES = {"silri": "SiLRI as released", "hil_serl": "HIL-SERL", "hg_dagger": "HG-DAgger", "conrft": "ConRFT"}


def _demonstration_env(env_id: str, env_kwargs: dict[str, Any], profile: str, seed: int) -> Any:
    """The task driven by the same simulated human, gating "always": what InitialDemonstrations records from."""
    import gymnasium as gym

    from silri_envs.copilots.simulated import SimulatedCopilot
    from silri_envs.gym_hil_tasks import GYM_HIL_TASKS, make_gym_hil_task

    gym_hil_task = {env: task for task, env in GYM_HIL_TASKS.items()}.get(env_id)
    task = gym.spec(env_id).kwargs.get("task") or gym_hil_task
    copilot = SimulatedCopilot(task, profile, "always", seed=seed)
    if gym_hil_task is not None:
        return make_gym_hil_task(gym_hil_task, copilot=copilot)
    return gym.make(env_id, **{**env_kwargs, "copilot": copilot, "copilot_profile": profile})


def copilot_free_trials(actor: Any, env_id: str, env_kwargs: dict[str, Any], episodes: int, seed: int) -> dict[str, Any]:
    """
    The trained policy alone, after the clock stopped: ``episodes`` copilot-free episodes of the task (seeds from
    100,000, as the step-based grid's trials), deterministic actions, the learner's observation statistics.

    :return: The success rate and the episodes, or a reason where the task has no copilot-free form here
    """
    import gymnasium as gym

    from silri_envs.evaluation import success_rate

    if episodes <= 0 or not env_id.startswith("silri/"):
        return {"success_rate": None, "episodes": 0, "reason": "no copilot-free form of this env id" if episodes else "off"}
    kwargs = {key: value for key, value in env_kwargs.items() if key not in ("copilot_profile", "gating")}
    env = gym.make(env_id, **kwargs, copilot_profile=None, copilot_seed=seed)
    normalize_obs = None if actor.normalizer is None else actor.normalizer.normalize_obs
    rate = success_rate(actor.model, env, episodes, seed=100_000, normalize_obs=normalize_obs)
    env.close()
    return {"success_rate": rate, "episodes": episodes, "policy_version": actor.version}


def tree_config(method: str) -> str:
    """
    :return: The zoo config of ``method`` in the tree this script belongs to: a worktree pinned for a study reads its
        own configs, not those of the checkout the venv's editable install points at
    """
    from sb3_silri.zoo.algorithms import CONFIG_NAMES
    from sb3_silri.zoo.config import default_config

    own = pathlib.Path(__file__).resolve().parents[1] / "zoo_configs" / f"{CONFIG_NAMES.get(method, method)}.yml"
    return str(own) if own.exists() else default_config(method)


def idle_check(seconds: float) -> dict[str, Any]:
    """:return: The machine monitor's verdict over ``seconds`` before anything of the run starts"""
    monitor = MachineMonitor(period=0.5)
    monitor.start()
    time.sleep(seconds)
    monitor.stop()
    return monitor.verdict()


def run(args: argparse.Namespace) -> dict[str, Any]:
    import gymnasium as gym
    import ray

    import sb3_silri
    import silri_envs  # noqa: F401  (registers the silri/ ids)
    from sb3_silri.distributed.actor import RobotActor
    from sb3_silri.distributed.ray_backend import NAMESPACE, RayLearnerLink, init_local, model_factory
    from sb3_silri.zoo.algorithms import ALGORITHMS
    from sb3_silri.zoo.config import read_config
    from silri_envs.record import record_demonstrations

    env_id = args.env_id or f"silri/{args.task}-v0"
    model_kwargs, env_kwargs, _, normalize = read_config(tree_config(args.method), env_id)
    if "copilot_profile" in env_kwargs or env_id.startswith("silri/"):
        env_kwargs.update(copilot_profile=args.profile, gating="sop")
    if args.method == "conrft":
        model_kwargs["offline_steps"] = args.conrft_offline_steps
    for item in args.params:
        # As sb3-silri-distributed --params: key:JSON over the config (e.g. scaling_kwargs:'{"target_critics": 2}').
        key, _, value = item.partition(":")
        model_kwargs[key] = keyword_value(value)
    cap, model_kwargs = split_settings(args.method, args.max_updates_per_transition, model_kwargs)
    make_model = model_factory(ALGORITHMS[args.method], seed=args.seed, **model_kwargs)
    make_actor_model = model_factory(
        ALGORITHMS[args.method], seed=args.seed, **{**model_kwargs, "buffer_size": 1, "intervention_buffer_size": 1}
    )
    env = EpisodeClock(gym.make(env_id, **env_kwargs))
    demo_env = _demonstration_env(env_id, env_kwargs, args.profile, args.seed)
    demonstrations = record_demonstrations(demo_env, n_episodes=args.demonstrations, seed=args.seed)
    demo_env.close()

    init_local(num_cpus=os.cpu_count())
    checkpoint_dir = args.output / "runs" / args.name
    options = dict(name="learner", namespace=NAMESPACE, max_concurrency=4, num_cpus=1, max_restarts=0)
    learner = (
        ray.remote(CountingLearner)
        .options(**options)
        .remote(
            make_model=make_model,
            observation_space=env.observation_space,
            action_space=env.action_space,
            checkpoint_dir=str(checkpoint_dir),
            # Checkpoints cost learner time the paper's runs did not spend: one at the end (the actor waits for it).
            checkpoint_every=10**9,
            normalize=normalize,
            torch_threads=args.learner_threads,
            max_updates_per_transition=cap,
        )
    )
    ray.get(learner.stats.remote())
    actor = RobotActor(
        lambda: env,
        make_actor_model,
        RayLearnerLink("learner"),
        control_hz=args.control_hz,
        sync_period=args.sync_period,
        sync_each_episode=not args.no_episode_sync,
        normalize=normalize,
        realtime_priority=True,
    )
    monitor = MachineMonitor(period=1.0)
    n_steps = round(args.minutes * 60 * args.control_hz)
    # The clock starts with online training: demonstrations in D_I, the learner starts from them, the arm moves.
    n_demonstration_transitions = ray.get(learner.add_demonstrations.remote(demonstrations))
    monitor.start()
    env.start()
    started = time.monotonic()
    counters = actor.run(n_steps, seed=args.seed)
    online_seconds = time.monotonic() - started
    monitor.stop()
    learner_counters = ray.get(learner.counters.remote())
    learner_package = ray.get(learner.package_file.remote())
    stats = ray.get(learner.stats.remote())
    health = ray.get(learner.health.remote())
    # The policy the learner held when the clock stopped: a published copy is made on request, between two bursts.
    ray.get(learner.get_parameters.remote(actor.version))
    time.sleep(1.0)
    version, parameters = ray.get(learner.get_parameters.remote(actor.version))
    if parameters is not None:
        actor._load_parameters(version, parameters)
    ray.get(learner.stop.remote())
    ray.shutdown()
    trials = copilot_free_trials(actor, env_id, env_kwargs, args.trials, args.seed)

    rows = merge_rows(env.rows, learner_counters[:-1])
    periods = np.array(actor.periods)
    verdict = monitor.verdict()
    period = 1.0 / args.control_hz
    return {
        "method": args.method,
        "name": NAMES.get(args.method, args.method),
        "task": args.task,
        "env_id": env_id,
        "profile": args.profile,
        "seed": args.seed,
        "control_hz": args.control_hz,
        "learner_threads": args.learner_threads,
        "max_updates_per_transition": cap,
        "minutes_requested": args.minutes,
        # The policy's lag: how often the actor fetched the learner's weights, and the learner steps between loads.
        "sync_period_s": args.sync_period,
        "sync_each_episode": not args.no_episode_sync,
        "online_seconds": online_seconds,
        "demonstrations": {"episodes": args.demonstrations, "transitions": n_demonstration_transitions},
        "counted": not verdict["busy"],
        "refusal": verdict.get("reason"),
        "machine": {
            **verdict,
            "before_start": args.idle_verdict,
            "processor": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
        },
        "control_loop": {
            "scheduling": actor.scheduling,
            "period_median_s": float(np.median(periods)) if len(periods) else None,
            "period_p99_s": float(np.percentile(periods, 99)) if len(periods) else None,
            "late_periods_share": float(np.mean(periods > 1.5 * period)) if len(periods) else None,
            "reset_seconds_total": float(np.sum(actor.reset_seconds)),
        },
        "actor_counters": counters,
        "learner_totals": {**learner_counters[-1], **{key: stats[key] for key in ("num_timesteps", "intervention_buffer")}},
        "summary": summarize_run(rows, period),
        "copilot_free_trials": trials,
        "episodes": rows,
        # Per episode, what Q, λ, β and the networks did (sb3_silri.common.health), with the churn per publication.
        "learner_health": health,
        "commit": subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip(),
        "package": {"actor": sb3_silri.__file__, "learner": learner_package},
        "config": {key: repr(value) for key, value in model_kwargs.items()},
        "config_file": tree_config(args.method),
    }


def summarize(folder: pathlib.Path) -> dict[str, Any]:
    """Print and return the cell's table: per method the censored medians and each method against SiLRI."""
    results = [json.loads(path.read_text()) for path in sorted(folder.glob("*.json")) if path.name != "summary.json"]
    counted = [r for r in results if r["counted"]]
    refused = [f"{r['method']} seed {r['seed']}: {r['refusal']}" for r in results if not r["counted"]]
    by_method: dict[str, list[dict]] = {}
    for result in counted:
        by_method.setdefault(result["method"], []).append(result)
    table = {}
    print(f"{folder}: {len(counted)} counted runs, {len(refused)} refused")
    for method, runs in by_method.items():
        summaries = [r["summary"] for r in runs]
        to = [s["to_target"] for s in summaries]
        table[method] = {
            "seeds": [r["seed"] for r in runs],
            "minutes_to_90": [t["minutes"] for t in to],
            "human_minutes_to_90": [t["human_minutes"] for t in to],
            "env_steps_to_90": [t["env_steps"] for t in to],
            "critic_updates_per_env_step": [s["critic_updates_per_env_step"] for s in summaries],
            "final_autonomous_success": [s["final_autonomous_success"] for s in summaries],
            "copilot_free_trials": [(r.get("copilot_free_trials") or {}).get("success_rate") for r in runs],
            "learner_steps_per_weight_load": [_learner_steps_per_load(r) for r in runs],
            "collapsed": [collapsed(s) for s in summaries],
        }
        print(
            f"  {NAMES.get(method, method):18s} minutes to 90 % {_cells(table[method]['minutes_to_90'])}  "
            f"human minutes {_cells(table[method]['human_minutes_to_90'])}  "
            f"critic updates/env step {_cells(table[method]['critic_updates_per_env_step'])}  "
            f"learner steps/weight load {_cells(table[method]['learner_steps_per_weight_load'])}  "
            f"collapsed {sum(table[method]['collapsed'])} of {len(runs)}"
        )
    comparisons = {}
    if "silri" in by_method:
        for method in by_method:
            if method != "silri":
                comparisons[method] = {
                    key: compare([r["summary"] for r in by_method["silri"]], [r["summary"] for r in by_method[method]], key)
                    for key in ("minutes", "human_minutes", "env_steps")
                }
                for key, value in comparisons[method].items():
                    print(
                        f"  SiLRI / {NAMES.get(method, method)} {key} to 90 %: {value['ratio']} "
                        f"(SiLRI faster in {value['first_faster_pairs']:g} of {value['pairs']} pairs, p = {value['p']:.3f})"
                    )
    summary = {"methods": table, "silri_against": comparisons, "refused": refused}
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    (folder / "runs.md").write_text("\n".join(run_rows(results)) + "\n")
    return summary


def run_rows(results: list[dict[str, Any]]) -> list[str]:
    """:return: A markdown table with one row per run (refused runs too, with the reason)"""
    lines = [
        "| method | seed | counted | minutes to 90 % | operator minutes to 90 % | env steps to 90 % | critic updates / env "
        "step at 90 % | over the run | learner steps / env step | learner steps / s | learner steps / weight load | final "
        "success | episodes | control period p99 (s) | other processes (cores, mean) | copilot-free trials |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(value: float | None, digits: int = 2) -> str:
        return "not reached" if value is None else f"{value:,.{digits}f}"

    for r in sorted(results, key=lambda r: (r["method"], r["seed"])):
        s, to = r["summary"], r["summary"]["to_target"]
        counted = "yes" if r["counted"] else f"no: {r['refusal']}"
        lines.append(
            f"| {NAMES.get(r['method'], r['method'])} | {r['seed']} | {counted} | {cell(to['minutes'])} | "
            f"{cell(to['human_minutes'])} | {cell(to['env_steps'], 0)} | {cell(to['critic_updates_per_env_step'], 1)} | "
            f"{s['critic_updates_per_env_step']:.1f} | {s['learner_steps_per_env_step']:.1f} | {_learner_speed(r)} | "
            f"{_cells([_learner_steps_per_load(r)])} | "
            f"{s['final_autonomous_success']:.2f} | {s['episodes']} | {r['control_loop']['period_p99_s']:.4f} | "
            f"{r['machine']['other_cores_mean']:.3f} | {_trials(r)} |"
        )
    return lines


def _learner_speed(result: dict[str, Any]) -> str:
    """:return: The learner's steps per second of its own time over the run (its compute, whatever slowed it)"""
    last = result["episodes"][-1] if result.get("episodes") else {}
    seconds = last.get("learner_seconds") or 0.0
    return f"{last['n_updates'] / seconds:.1f}" if seconds > 0 and "n_updates" in last else "—"


def _learner_steps_per_load(result: dict[str, Any]) -> float | None:
    """:return: Learner steps per weight load by the actor over the run (the policy's lag, in updates)"""
    loads = (result.get("actor_counters") or {}).get("parameter_updates") or 0
    steps = (result.get("learner_totals") or {}).get("n_updates")
    return steps / loads if loads and steps is not None else None


def _trials(result: dict[str, Any]) -> str:
    trials = result.get("copilot_free_trials") or {}
    return "not run" if trials.get("success_rate") is None else f"{trials['success_rate']:.2f} of {trials['episodes']}"


def _cells(values: list[float | None]) -> str:
    return "/".join("—" if v is None else f"{v:.1f}" for v in values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", choices=METHODS, default="silri")
    parser.add_argument("--task", default="FetchReach", help="a silri_envs task (silri/<task>-v0) or gym-hil's")
    parser.add_argument("--env-id", default=None, help="the env id, when it is not silri/<task>-v0")
    parser.add_argument("--profile", default="unskilled", help="the simulated human")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--minutes", type=positive_float, default=8.0, help="minutes of online training (real time)")
    parser.add_argument("--control-hz", type=positive_float, default=10.0)
    parser.add_argument("--learner-threads", type=int, default=2, help="torch threads of the learner")
    parser.add_argument(
        "--max-updates-per-transition",
        type=learner_cap,
        default=None,
        help=f"hold the learner to this many learner steps per env step (default: the split's, {default_caps()}; 1: the "
        "step-based grid's 2 critic + 1 actor updates; none: it runs free, as in issue 27's declared cells)",
    )
    parser.add_argument(
        "--sync-period", type=positive_float, default=2.0, help="seconds between the actor's weight fetches in an episode"
    )
    parser.add_argument(
        "--no-episode-sync",
        action="store_true",
        help="fetch only every --sync-period, not also at each episode's end (the policy's lag, measured alone)",
    )
    parser.add_argument(
        "--params", nargs="*", default=[], help="key:value (JSON values): model arguments over the config, recorded"
    )
    parser.add_argument("--demonstrations", type=int, default=20, help="episodes recorded before the clock starts")
    parser.add_argument("--conrft-offline-steps", type=int, default=2000)
    parser.add_argument("--trials", type=int, default=15, help="copilot-free episodes of the final policy (0: none)")
    parser.add_argument("--idle-seconds", type=float, default=5.0, help="the idle check before the run")
    parser.add_argument("--force", action="store_true", help="run even when the idle check finds the machine busy")
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("benchmarks/results/real_time"))
    parser.add_argument("--summarize", type=pathlib.Path, default=None, help="print a folder's table instead of running")
    args = parser.parse_args()
    if args.summarize is not None:
        summarize(args.summarize)
        return
    args.name = f"{args.method}__{args.task}__{args.profile}__{args.seed}"
    path = args.output / f"{args.name}.json"
    if path.exists():
        print(f"{path} exists: not run again")
        return
    args.idle_verdict = idle_check(args.idle_seconds)
    if args.idle_verdict["busy"] and not args.force:
        raise SystemExit(f"real_time.py: the machine is not idle ({args.idle_verdict['reason']}): stop what runs, or --force")
    result = run(args)
    args.output.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))
    summary = result["summary"]
    print(
        f"{args.name}: {'counted' if result['counted'] else 'REFUSED: ' + str(result['refusal'])}; "
        f"{summary['episodes']} episodes, {summary['env_steps']} env steps in {summary['minutes']:.1f} min; "
        f"to 90 %: {summary['to_target']}; final {summary['final_autonomous_success']:.2f}; "
        f"critic updates/env step {summary['critic_updates_per_env_step']:.2f}; "
        f"control periods p99 {result['control_loop']['period_p99_s']}"
    )


if __name__ == "__main__":
    sys.exit(main())
