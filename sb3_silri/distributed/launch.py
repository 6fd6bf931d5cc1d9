"""Run the actor–learner split from a zoo config: ``sb3-silri-distributed`` (or ``python -m sb3_silri.distributed.launch``).

The command runs on the robot's computer: it makes the env there (robot, cameras, teleop device), starts
the learner as a named, detached Ray actor (on a GPU node with ``--learner-gpus 1``) or reconnects to the
one already running under that name, and then drives the robot in this process.

    # one machine (a private Ray instance on 127.0.0.1):
    sb3-silri-distributed --algo silri --env silri/Franka-v0 --checkpoint-dir runs/franka
    # two machines: `ray start --head --node-ip-address <server>` on the GPU server,
    # `ray start --address <server>:6379` here, then:
    sb3-silri-distributed --algo silri --env silri/Franka-v0 --checkpoint-dir /shared/runs/franka \\
        --address auto --learner-gpus 1
"""

import argparse
import json
import math
import os
import signal
import socket
import sys
from typing import Any, NamedTuple

from sb3_silri.distributed.actor import RobotActor
from sb3_silri.distributed.ray_backend import (
    NAMESPACE,
    RayLearnerLink,
    init_local,
    model_factory,
    start_learner,
)
from silri_envs import interrupts
from silri_envs.cli_types import keyword_arguments, positive_float


def check_reachable(address: str, timeout_s: float) -> None:
    """
    Fail fast on a cluster address nobody answers at: ``ray.init`` keeps retrying a wrong ``host:port``.

    :param address: ``--address`` as given: ``auto`` and ``ray://`` client addresses are left to Ray
    :param timeout_s: How long a TCP connection to the head's port may take
    :raises SystemExit: Naming the address and the fix, when nothing accepts the connection in time, or when what
        answers is not a Ray head
    """
    if address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise SystemExit(f"--address {address!r} is not host:port (the head's GCS port, 6379 by default) or auto")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s) as connection:
            # Ray's head (its GCS) is a gRPC server: it answers HTTP/2's connection preface with a SETTINGS frame.
            # Another service on that port (a web server, ...) would leave ray.init retrying for minutes.
            connection.sendall(HTTP2_PREFACE)
            answer = _read_some(connection, 9)
    except OSError as error:
        raise SystemExit(
            f"no Ray head answers at {address} within {timeout_s:g} s ({error.strerror or error}): start it there with "
            f"`ray start --head --port {port}`, or fix --address"
        ) from None
    if len(answer) < 9 or answer[3] != HTTP2_SETTINGS:
        heard = answer[:20].decode("latin-1").splitlines()[0] if answer else "nothing"
        raise SystemExit(
            f"{address} is not a Ray head (it answered {heard!r}, not gRPC): give the head's GCS port "
            "(6379 unless `ray start --head --port` says otherwise), or fix --address"
        )


#: HTTP/2's client connection preface: the magic string and an empty SETTINGS frame.
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
HTTP2_SETTINGS = 4


def _read_some(connection: socket.socket, n_bytes: int) -> bytes:
    """:return: Up to ``n_bytes`` the peer sends before it closes or the connection's timeout passes"""

    answer = b""
    try:
        while len(answer) < n_bytes:
            chunk = connection.recv(n_bytes - len(answer))
            if not chunk:
                break
            answer += chunk
    except (TimeoutError, ConnectionResetError):
        pass
    return answer


class SplitDefault(NamedTuple):
    """What the split runs a method with where the config and the command line say nothing."""

    #: Learner steps per env step received (:class:`~sb3_silri.distributed.learner.Learner`'s cap)
    learner_cap: float
    #: policy_kwargs entries, each kept only where the config and --params leave it unset
    policy_kwargs: dict[str, Any]


#: The split's defaults for a method without its own entry in SPLIT_DEFAULTS.
DEFAULT_SPLIT = SplitDefault(learner_cap=2.0, policy_kwargs={})
#: The methods whose defaults issue 38's declared design rule chose (docs/results.md): with DroQ's critic dropout, 8
#: learner steps per env step reached 50 % no later than 2 on three seeds, and ended no more than 0.1 lower; without
#: it, 8 was the worst setting measured, so the methods that rule did not measure keep DEFAULT_SPLIT.
SPLIT_DEFAULTS = {
    "silri": SplitDefault(learner_cap=8.0, policy_kwargs={"critic_dropout": 0.01}),
    "hil_serl": SplitDefault(learner_cap=8.0, policy_kwargs={"critic_dropout": 0.01}),
}


def default_caps() -> str:
    """:return: The learner caps by default, in words, for a command line's help"""
    per_method = ", ".join(f"{default.learner_cap:g} for {algo}" for algo, default in SPLIT_DEFAULTS.items())
    return f"{per_method}, {DEFAULT_SPLIT.learner_cap:g} otherwise"


def learner_cap(text: str) -> float:
    """:return: ``text`` as a cap > 0 (:func:`~silri_envs.cli_types.positive_float`), or infinity for ``none``"""
    return math.inf if text.strip().lower() == "none" else positive_float(text)


def split_settings(algo: str, cap: float | None, model_kwargs: dict[str, Any]) -> tuple[float | None, dict[str, Any]]:
    """
    The split's defaults for ``algo`` (:data:`SPLIT_DEFAULTS`): its learner cap and policy_kwargs entries.

    :param algo: The zoo algorithm's name
    :param cap: The cap asked for (infinity: none), or None for the method's
    :param model_kwargs: The model's arguments from the config and the command line (not changed)
    :return: The cap (None: none, as :class:`~sb3_silri.distributed.learner.Learner` takes it) and the model's
        arguments, with each split default the config and command line left unset
    """
    default = SPLIT_DEFAULTS.get(algo, DEFAULT_SPLIT)
    if cap is None:
        cap = default.learner_cap
    elif math.isinf(cap):
        cap = None
    given = model_kwargs.get("policy_kwargs") or {}
    defaults = dict(default.policy_kwargs)
    if given.get("layer_norm") is False:  # DroQ's dropout comes before a LayerNorm: critics without one keep no dropout
        defaults.pop("critic_dropout", None)
    policy_kwargs = {**defaults, **given}
    return cap, {**model_kwargs, "policy_kwargs": policy_kwargs} if policy_kwargs else dict(model_kwargs)


def arguments_parser() -> argparse.ArgumentParser:
    """:return: The launcher's command line"""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="silri")
    parser.add_argument("--env", required=True, help="a registered id, e.g. silri/Franka-v0")
    parser.add_argument("--conf-file", default=None, help="zoo config (default: this package's <algo>.yml)")
    parser.add_argument("--env-kwargs", nargs="*", default=[], help="key:value pairs or one JSON object: over the config")
    parser.add_argument("--params", nargs="*", default=[], help="model arguments over the config, as --env-kwargs")
    parser.add_argument("--checkpoint-dir", required=True)
    parser.add_argument("--checkpoint-every", type=int, default=1_000, help="transitions between checkpoints")
    parser.add_argument("--resume", action="store_true", help="start the learner from its latest checkpoint")
    parser.add_argument(
        "--new-run", action="store_true", help="CHECKPOINT_DIR holds another run: checkpoint into a new sub-folder of it"
    )
    parser.add_argument(
        "--demonstrations",
        default=None,
        help="demonstrations into D_I: a LeRobotDataset folder (on the learner's node) or a Minari dataset id",
    )
    parser.add_argument(
        "--spool-dir",
        default=None,
        help="the actor's folder holding every step until a learner checkpoint does (default: CHECKPOINT_DIR/spool/ACTOR_ID); "
        "a restarted actor sends what a killed one left there",
    )
    parser.add_argument(
        "--max-updates-per-transition",
        type=learner_cap,
        default=None,
        help=f"learner steps per received env step at most (default: the method's, {default_caps()}; none: the learner "
        "runs free)",
    )
    parser.add_argument(
        "--learner-restarts", type=int, default=3, help="restarts of a learner whose process dies (each from its checkpoint)"
    )
    parser.add_argument("--steps", type=int, default=None, help="env steps to run (default: the config's n_timesteps)")
    parser.add_argument("--address", default=None, help="Ray cluster address; none starts a private local instance")
    parser.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to reach --address before giving up")
    parser.add_argument("--learner-name", default="learner")
    parser.add_argument("--learner-gpus", type=float, default=0)
    parser.add_argument("--actor-id", default="actor-0")
    parser.add_argument("--control-hz", type=float, default=10.0)
    parser.add_argument(
        "--realtime", action="store_true", help="control loop at SCHED_FIFO where the OS permits (what it granted is printed)"
    )
    parser.add_argument("--seed", type=int, default=0)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = arguments_parser().parse_args(argv)
    if args.new_run and args.resume:
        raise SystemExit("sb3-silri-distributed: --new-run starts a new run and --resume continues one: choose one of them")
    if args.new_run:
        from sb3_silri.common.checkpoint_folder import new_run_folder

        args.checkpoint_dir = new_run_folder(args.checkpoint_dir, "sb3-silri-distributed")
    if args.address is not None:
        check_reachable(args.address, args.connect_timeout)

    import gymnasium as gym
    import ray

    import silri_envs  # noqa: F401  (registers the silri/ ids)
    from sb3_silri.zoo.algorithms import ALGORITHMS
    from sb3_silri.zoo.config import default_config, read_config

    if args.algo not in ALGORITHMS:
        raise SystemExit(f"unknown algorithm {args.algo!r}; known: {sorted(ALGORITHMS)}")
    try:
        model_kwargs, env_kwargs, budget, normalize = read_config(args.conf_file or default_config(args.algo), args.env)
    except ValueError as error:  # a damaged config: one line naming it
        raise SystemExit(f"sb3-silri-distributed: {error}") from None
    if normalize is not None and normalize.get("norm_reward", True):
        raise SystemExit(f"{args.env}: the actor-learner split normalises observations only; set norm_reward: False")
    try:
        env_kwargs.update(keyword_arguments(args.env_kwargs))
        model_kwargs.update(keyword_arguments(args.params))
    except argparse.ArgumentTypeError as error:
        raise SystemExit(f"sb3-silri-distributed: {error}") from None
    if args.demonstrations is not None:
        if os.path.isfile(os.path.join(args.demonstrations, "meta", "info.json")):
            model_kwargs["lerobot_demonstrations"] = os.path.abspath(args.demonstrations)
        elif os.path.exists(args.demonstrations):
            raise SystemExit(
                f"sb3-silri-distributed: {args.demonstrations} is a folder but not a LeRobotDataset (no meta/info.json): "
                "record one with python -m silri_envs.record --format lerobot, or give a Minari dataset id"
            )
        else:
            model_kwargs["demonstrations"] = args.demonstrations
    cap, model_kwargs = split_settings(args.algo, args.max_updates_per_transition, model_kwargs)
    print(
        f"sb3-silri-distributed: {args.algo}, at most {'any' if cap is None else f'{cap:g}'} learner steps per env step "
        f"(--max-updates-per-transition), policy_kwargs {model_kwargs.get('policy_kwargs', {})}"
    )
    make_model = model_factory(ALGORITHMS[args.algo], seed=args.seed, **model_kwargs)
    # The actor uses the policy only: no need for buffers of the learner's size on the robot's computer.
    actor_kwargs = {
        key: value for key, value in model_kwargs.items() if key not in ("demonstrations", "lerobot_demonstrations")
    }
    make_actor_model = model_factory(
        ALGORITHMS[args.algo], seed=args.seed, **{**actor_kwargs, "buffer_size": 1, "intervention_buffer_size": 1}
    )
    # Ctrl-C or SIGTERM: the actor finishes its control step, and every step so far reaches a learner checkpoint.
    # Installed before anything starts, so that a stop while the learner starts or a killed predecessor's steps are
    # sent is kept for the control loop (which then takes no step).
    interrupts.install("finishing the control step, then sending every step to the learner's checkpoint")
    env = gym.make(args.env, **env_kwargs)
    if args.address is None:
        init_local()
    else:
        ray.init(address=args.address, namespace=NAMESPACE)
    interrupts.restore()  # ray.init replaced the SIGTERM handler with one that exits at once
    try:
        learner = ray.get_actor(args.learner_name, namespace=NAMESPACE)
        print(f"sb3-silri-distributed: joining the running learner {args.learner_name!r}")
    except ValueError:
        # Keep the handle: Ray ends a non-detached actor once no handle to it is left.
        learner = start_learner(
            name=args.learner_name,
            num_gpus=args.learner_gpus,
            make_model=make_model,
            observation_space=env.observation_space,
            action_space=env.action_space,
            checkpoint_dir=args.checkpoint_dir,
            checkpoint_every=args.checkpoint_every,
            resume=args.resume,
            detached=args.address is not None,
            max_restarts=args.learner_restarts,
            normalize=normalize,
            max_updates_per_transition=cap,
        )
        print(f"sb3-silri-distributed: learner {args.learner_name!r} started, checkpoints in {args.checkpoint_dir}")
    actor = RobotActor(
        lambda: env,
        make_actor_model,
        RayLearnerLink(args.learner_name),
        actor_id=args.actor_id,
        spool_dir=args.spool_dir or os.path.join(args.checkpoint_dir, "spool", args.actor_id),
        control_hz=args.control_hz,
        normalize=normalize,
        realtime_priority=args.realtime,
    )
    # A killed predecessor's steps go first, so that the budget counts them: like the zoo's --resume, a resumed split
    # continues to the same total of env steps.
    actor.send_recovered()
    total = args.steps or budget
    done = ray.get(learner.stats.remote())["num_timesteps"]
    if done:
        print(f"sb3-silri-distributed: {done} env steps already with the learner, {max(total - done, 0)} to go")
    to_go = 0 if interrupts.requested() is not None else max(total - done, 0)
    counters = actor.run(to_go, seed=args.seed, stop=lambda: interrupts.requested() is not None)
    print(f"sb3-silri-distributed: control loop scheduling {actor.scheduling}")
    print(f"sb3-silri-distributed: learner {json.dumps(ray.get(learner.stats.remote()))}")
    print(f"sb3-silri-distributed: {json.dumps(counters)}")
    signum = interrupts.requested()
    if signum is not None:
        print(
            f"sb3-silri-distributed: stopped by {signal.Signals(signum).name} after {counters['steps']} env steps, all of "
            f"them ({counters['stored_transitions']} transitions with those recovered) in the learner's checkpoint in "
            f"{args.checkpoint_dir}; continue with the same command and --resume",
            file=sys.stderr,
        )
        raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
