"""False-positive / false-negative rates of the success classifier before and after online corrections.

1. Label the frames of ``--initial-episodes`` episodes with the env's true success and train the classifier.
2. Run ``--online-episodes`` episodes with ``ClassifierReward`` and a simulated person who corrects the
   classifier's mistakes (missing each with probability ``--miss-rate``); the classifier is retrained
   after every episode that brought corrections.
3. Measure both error rates on ``--test-episodes`` held-out episodes, before and after.

The camera is ``FETCH_TABLE_CAMERA`` (block and goal marker in view beside the gripper), 84 × 84. Each classifier of
``--classifiers`` goes through the same three steps on the same labelled and held-out frames: the small CNN
(``cnn``), and a frozen ResNet backbone with HIL-SERL's head (``resnet10``, ``resnet18``; random weights unless
``--backbone-weights`` names a file).

    python benchmarks/classifier_corrections.py --classifiers cnn resnet10 --output benchmarks/results/classifier
"""

import argparse
import json
import pathlib
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch as th

import silri_envs  # noqa: F401
from silri_envs.classifier import LabelBuffer, SuccessClassifier, collect_labelled_frames, error_rates, train_classifier
from silri_envs.wrappers.classifier_reward import ClassifierReward, simulated_corrections
from silri_envs.wrappers.observations import FETCH_TABLE_CAMERA

CAMERAS = {"table_image": FETCH_TABLE_CAMERA}


def run(args: argparse.Namespace) -> dict:
    th.manual_seed(args.seed)

    def make(**kwargs) -> gym.Env:
        return gym.make(
            args.env_id, copilot_profile=args.profile, gating="always", image_size=args.image_size, cameras=CAMERAS, **kwargs
        )

    keys = list(CAMERAS)
    frames, labels = collect_labelled_frames(make(reward_mode="env", copilot_seed=1), args.initial_episodes, keys, seed=0)
    test_frames, test_labels = collect_labelled_frames(
        make(reward_mode="env", copilot_seed=2), args.test_episodes, keys, seed=10_000
    )
    return {kind: corrected(args, kind, make, keys, frames, labels, test_frames, test_labels) for kind in args.classifiers}


def corrected(
    args: argparse.Namespace,
    kind: str,
    make: Callable[..., gym.Env],
    keys: list[str],
    frames: dict[str, np.ndarray],
    labels: np.ndarray,
    test_frames: dict[str, np.ndarray],
    test_labels: np.ndarray,
) -> dict:
    """:return: One classifier's error rates before and after the online corrections, and what happened between"""
    th.manual_seed(args.seed)
    backbone = None if kind == "cnn" else kind
    classifier = SuccessClassifier(keys, args.image_size, backbone=backbone, backbone_weights=args.backbone_weights)
    started = time.perf_counter()
    train_classifier(classifier, frames, labels, epochs=args.epochs, seed=args.seed)
    training_seconds = time.perf_counter() - started
    before = error_rates(classifier, test_frames, test_labels)

    buffer = LabelBuffer(keys)
    for index in range(len(labels)):
        buffer.add({key: frames[key][index] for key in keys}, bool(labels[index]))
    env = ClassifierReward(
        make(reward_mode="env", copilot_seed=3),
        classifier,
        label_buffer=buffer,
        corrections=simulated_corrections(args.miss_rate, seed=args.seed),
        retrain_epochs=args.retrain_epochs,
    )
    idle = np.zeros(4, dtype=np.float32)
    for episode in range(args.online_episodes):
        env.reset(seed=20_000 + episode)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(idle)
            done = terminated or truncated
    if env.retrain_due:
        env.retrain()  # the last episode's corrections (a reset would have trained on them)
    after = error_rates(classifier, test_frames, test_labels)
    env.close()
    return {
        "classifier": kind,
        "first_training_seconds": training_seconds,
        "env_id": args.env_id,
        "image_size": args.image_size,
        "initial_frames": len(labels),
        "test_frames": len(test_labels),
        "test_successes": int(test_labels.sum()),
        "corrections": buffer.n_corrections,
        "retrains": env.n_retrains,
        "miss_rate": args.miss_rate,
        "epochs": args.epochs,
        "retrain_epochs": args.retrain_epochs,
        "labelled_frames_after": len(buffer),
        "before": before,
        "after": after,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-id", default="silri/FetchPushImage-v0")
    parser.add_argument("--profile", default="unskilled")
    parser.add_argument("--image-size", type=int, default=84)
    parser.add_argument("--initial-episodes", type=int, default=20)
    parser.add_argument("--online-episodes", type=int, default=20)
    parser.add_argument("--test-episodes", type=int, default=10)
    parser.add_argument("--miss-rate", type=float, default=0.1)
    parser.add_argument("--epochs", type=int, default=40, help="epochs of the first training")
    parser.add_argument("--retrain-epochs", type=int, default=10, help="epochs of each retraining after corrections")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--classifiers", nargs="+", choices=["cnn", "resnet10", "resnet18"], default=["cnn"])
    parser.add_argument("--backbone-weights", default=None, help="a torchvision-layout .pth for the backbone")
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    results = run(args)
    for kind, result in results.items():
        print(
            f"{kind} on {result['env_id']}: before corrections FP {result['before']['false_positive_rate']:.3f} "
            f"FN {result['before']['false_negative_rate']:.3f}; after {result['corrections']} corrections "
            f"({result['retrains']} retrains) FP {result['after']['false_positive_rate']:.3f} "
            f"FN {result['after']['false_negative_rate']:.3f} on {result['test_frames']} held-out frames "
            f"(first training {result['first_training_seconds']:.0f} s)"
        )
    if args.output is not None:
        args.output.mkdir(parents=True, exist_ok=True)
        name = "classifier_corrections.json" if list(results) == ["cnn"] else "classifier_corrections_backbone.json"
        (args.output / name).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
