"""The learning tests' own settings over several seeds, so that each test's bar has a measured margin.

Each CI learning test trains one seed and asserts a success rate. A bar set at what that one seed reached breaks
with any change in a dependency's numerics (issue 14: HIL-SERL's test got 0.83 < 0.9 on a fresh machine). This
runs each test's exact setting (``tests/conftest.py``'s helpers) for ``--seeds`` and writes every seed's success
to ``benchmarks/results/learning_test_margins.json``; the tests' bars sit below the worst seed measured here.

    python benchmarks/learning_test_margins.py --tests hil_serl conrft --seeds 0 1 2 3 4
"""

import argparse
import json
import os
import pathlib
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))

import torch as th

th.set_num_threads(1)


def hil_serl(seed: int) -> float:
    from conftest import train_with_unskilled_human
    from sb3_silri import HILSERL

    return train_with_unskilled_human(HILSERL, 3_000, seed=seed)


def conrft(seed: int) -> float:
    from conftest import train_with_unskilled_human
    from sb3_silri import ConRFT

    return train_with_unskilled_human(ConRFT, 5_000, seed=seed, offline_steps=1_000)


def hg_dagger(seed: int) -> float:
    from conftest import make_fetch_reach
    from sb3_silri import HGDAgger
    from silri_envs.episodes import record_episodes
    from silri_envs.evaluation import success_rate
    from silri_envs.experts import FetchReachExpert

    model = HGDAgger("MultiInputPolicy", make_fetch_reach(), learning_starts=0, seed=seed)
    model.add_demonstrations(record_episodes(make_fetch_reach(), FetchReachExpert(gain=0.15), 20, seed=seed))
    model.learn(3_000)
    return success_rate(model, make_fetch_reach(), 30, seed=1_000)


def silri(seed: int) -> float:
    """The setting of ``tests/sb3-silri/test_learning.py``: the best of the evaluations at 2k, 3k, ..., 6k env steps."""
    from conftest import make_fetch_reach
    from sb3_silri import SiLRI
    from silri_envs.episodes import record_episodes
    from silri_envs.evaluation import success_rate
    from silri_envs.experts import FetchReachExpert

    model = SiLRI("MultiInputPolicy", make_fetch_reach(), learning_starts=0, seed=seed)
    model.add_demonstrations(record_episodes(make_fetch_reach(), FetchReachExpert(gain=0.15), 20, seed=seed))
    best = 0.0
    while model.num_timesteps < 6_000:
        model.learn(1_000, reset_num_timesteps=False)
        if model.num_timesteps >= 2_000:
            best = max(best, success_rate(model, make_fetch_reach(), 30, seed=1_000))
            if best >= 0.9:
                break
    return best


def end_to_end_push(seed: int) -> dict[str, float]:
    """
    The setting of ``tests/sb3-silri/test_end_to_end_push.py``: demonstrations alone, the last 100 episodes, the final
    trials.
    """
    import numpy as np

    from sb3_silri.analysis import hil_push

    result = hil_push.run("FetchPush", budget=20_000, eval_every=5_000, eval_episodes=30, seed=seed)
    late = float(np.mean([episode["autonomous_success"] for episode in result["episodes"][-100:]]))
    return {
        "demonstrations_alone": result["demonstrations_alone"],
        "last_100_episodes": late,
        "final_copilot_free": result["history"][-1]["copilot_free_success"],
    }


SETTINGS = {"hil_serl": hil_serl, "conrft": conrft, "hg_dagger": hg_dagger, "silri": silri, "end_to_end_push": end_to_end_push}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tests", nargs="+", default=list(SETTINGS), choices=SETTINGS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("benchmarks/results/learning_test_margins.json"))
    args = parser.parse_args()
    results = json.loads(args.output.read_text()) if args.output.exists() else {}
    for name in args.tests:
        for seed in args.seeds:
            started = time.perf_counter()
            success = SETTINGS[name](seed)
            results.setdefault(name, {})[str(seed)] = success
            print(f"{name} seed {seed}: {success} ({time.perf_counter() - started:.0f} s)", flush=True)
            args.output.write_text(json.dumps(results, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
