"""The learner's updates per second from cameras (silri/FetchReachImage-v0, 2 × 3×84×84 + state), side by side in
one process: SB3's NatureCNN trained from scratch, the ResNet-10 backbone frozen, the ResNet-10 backbone trained, and
the frozen ResNet-10's features cached (computed once per frame in the env by silri_envs.wrappers.BackboneFeatures,
the learner running only the heads: CachedFeaturesExtractor). One update is SiLRI's learner step (2 critic steps,
1 actor step, 1 λ step) on 128 D_R + 128 D_I transitions. Also the env steps per second while collecting (rendering,
the simulated human and, when cached, the backbone on each new frame), and the bytes of one stored observation.

    python benchmarks/image_learner_speed.py --updates 20 --output benchmarks/results/image_learner_speed.json
"""

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np
import torch as th

import silri_envs  # noqa: F401
from sb3_silri import SiLRI
from sb3_silri.common.vision import CachedFeaturesExtractor, PretrainedImageExtractor
from silri_envs.wrappers.backbone_features import BackboneFeatures

SETTINGS = {
    "nature_cnn": {},
    "resnet10_frozen": dict(features_extractor_class=PretrainedImageExtractor, features_extractor_kwargs=dict()),
    "resnet10_trained": dict(
        features_extractor_class=PretrainedImageExtractor, features_extractor_kwargs=dict(freeze_backbone=False)
    ),
    "resnet10_cached": dict(features_extractor_class=CachedFeaturesExtractor),
}
#: The settings whose env computes the frozen backbone's features (BackboneFeatures).
CACHED = frozenset({"resnet10_cached"})


def updates_per_second(setting: str, updates: int, collect: int, seed: int) -> dict:
    env = gym.make("silri/FetchReachImage-v0", copilot_profile="unskilled", gating="sop", time_limit=50)
    if setting in CACHED:
        env = BackboneFeatures(env)
    model = SiLRI(
        "MultiInputPolicy",
        env,
        buffer_size=2_000,
        intervention_buffer_size=2_000,
        learning_starts=10**9,  # collect only; the timed updates come after
        behavior_kwargs=dict(pretrain_steps=0),
        actor_pretrain_steps=0,
        seed=seed,
        policy_kwargs=dict(net_arch=[256, 256], **SETTINGS[setting]),
    )
    started = time.perf_counter()
    model.learn(collect)
    env_steps_per_second = collect / (time.perf_counter() - started)
    observation_bytes = (
        sum(
            value.nbytes
            for value in model.replay_buffer.observations.values()  # type: ignore[union-attr]
        )
        / model.replay_buffer.buffer_size
    )
    model.train_behavior(1)  # β fitted once: the learner step then includes the constraint and λ
    model.train(2, batch_size=128)  # warm-up
    started = time.perf_counter()
    model.train(updates, batch_size=128)
    seconds = time.perf_counter() - started
    trainable = sum(p.numel() for p in model.actor.parameters() if p.requires_grad)
    total = sum(p.numel() for p in model.actor.parameters())
    return {
        "updates_per_second": updates / seconds,
        "env_steps_per_second": env_steps_per_second,
        "observation_bytes": observation_bytes,
        "actor_parameters": total,
        "actor_trainable": trainable,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--collect", type=int, default=120, help="env steps collected first (the SOP human fills D_I)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--output", type=pathlib.Path, default=None)
    parser.add_argument("--settings", nargs="*", choices=sorted(SETTINGS), default=None, help="default: all")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    np.random.seed(args.seed)
    results = {"threads": args.threads, "updates": args.updates}
    parser_settings = args.settings or list(SETTINGS)
    for setting in parser_settings:
        results[setting] = updates_per_second(setting, args.updates, args.collect, args.seed)
        result = results[setting]
        print(
            f"{setting}: {result['updates_per_second']:.2f} updates/s, {result['env_steps_per_second']:.1f} env steps/s, "
            f"{result['observation_bytes']:,.0f} bytes per stored observation, actor {result['actor_trainable']:,} "
            f"of {result['actor_parameters']:,} parameters trainable",
            flush=True,
        )
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
