"""Gradient steps per second of SiLRI against SB3's TD3 with the same networks and the same batch, side by side.

Both learners get the same env (FetchReach-v4, state observations), the same [256, 256] actor and critics,
the same 256-transition batch (SiLRI: 128 from D_R + 128 from D_I) and filled buffers; only ``train()`` is
timed, alternating the two in rounds so that machine noise hits both alike.

    python benchmarks/gradient_steps.py --steps 500 --rounds 3 --output benchmarks/results/gradient_steps.json
"""

import argparse
import json
import pathlib
import platform
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import TD3
from stable_baselines3.common.logger import configure

import silri_envs  # noqa: F401  (registers the Fetch ids)
from sb3_silri import SiLRI
from silri_envs.episodes import record_episodes
from silri_envs.experts import FetchReachExpert
from silri_envs.wrappers import SparseRewardWrapper


def _fill(model: TD3, n_steps: int) -> None:
    model.learning_starts = n_steps
    model.learn(n_steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="gradient steps per timed round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds per algorithm")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--output", type=pathlib.Path, default=None, help="JSON results file")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    def make_env() -> gym.Env:
        return SparseRewardWrapper(gym.make("FetchReach-v4"))

    net = dict(net_arch=[256, 256])
    td3 = TD3("MultiInputPolicy", make_env(), batch_size=256, policy_delay=1, policy_kwargs=net, device=args.device, seed=0)
    silri = SiLRI(
        "MultiInputPolicy",
        make_env(),
        batch_size=128,
        intervention_batch_size=128,
        policy_kwargs=net,
        device=args.device,
        seed=0,
    )
    silri.add_demonstrations(record_episodes(make_env(), FetchReachExpert(gain=0.3), 20, seed=0))
    for model in (td3, silri):
        _fill(model, 1000)
        model.set_logger(configure(None, []))
    silri.train(1, 128)  # β pre-training happens here, outside the timed rounds

    timings: dict[str, list[float]] = {"TD3": [], "SiLRI": []}
    for _ in range(args.rounds):
        for name, model, batch in (("TD3", td3, 256), ("SiLRI", silri, 128)):
            start = time.perf_counter()
            model.train(args.steps, batch)
            timings[name].append(args.steps / (time.perf_counter() - start))
    result = {
        "machine": f"{platform.processor() or platform.machine()}, {th.get_num_threads()} torch thread(s), {args.device}",
        "torch": th.__version__,
        "steps_per_round": args.steps,
        "td3_steps_per_s": float(np.median(timings["TD3"])),
        "silri_steps_per_s": float(np.median(timings["SiLRI"])),
        "rounds": timings,
    }
    result["silri_over_td3"] = result["silri_steps_per_s"] / result["td3_steps_per_s"]
    print(
        f"TD3 {result['td3_steps_per_s']:.1f} steps/s, SiLRI {result['silri_steps_per_s']:.1f} steps/s, "
        f"ratio SiLRI/TD3 = {result['silri_over_td3']:.2f} (median of {args.rounds} rounds of {args.steps})"
    )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
