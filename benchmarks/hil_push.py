"""End to end on FetchPush: 20 unskilled demonstrations, then SiLRI with SOP-gated unskilled interventions.

The command line of :mod:`sb3_silri.analysis.hil_push` (what it measures is described there).

    python benchmarks/hil_push.py --budget 20000 --output benchmarks/results/hil_push.json
"""

import argparse
import json
import pathlib

import torch as th

from sb3_silri.analysis.hil_push import run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--profile", default="unskilled")
    parser.add_argument("--budget", type=int, default=20_000)
    parser.add_argument("--offline-steps", type=int, default=1_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    result = run(args.task, args.budget, args.offline_steps, args.eval_every, args.eval_episodes, args.seed, args.profile)
    print(json.dumps(result["history"], indent=1))
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
