"""A learned success classifier on camera images, and the data it learns from.

    python -m silri_envs.classifier --env-id silri/FetchReachImage-v0 --episodes 20 --output classifier.pt
    python -m silri_envs.classifier --env-id silri/Franka-v0 --device keyboard --image-keys wrist_image --output classifier.pt

trains one from frames that a simulated human's episodes label with the env's own success signal, or, on a real arm,
from frames a person labels with the device's success and failure keys while driving (the frames are kept on Ctrl-C,
and a second session adds to them); during training a person's corrections retrain it (``ClassifierReward``).
"""

import argparse
import itertools
import os
import pathlib
import signal
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from torch import nn

from silri_envs import interrupts
from silri_envs.cli_types import keyword_arguments, positive_int
from silri_envs.info_keys import IS_SUCCESS


class SuccessClassifier(nn.Module):
    """
    A success logit from the given uint8 channel-first camera images: a small CNN over the cameras stacked along
    channels (``backbone=None``), or each camera through a frozen ResNet backbone (shared by the cameras) and a
    trainable HIL-SERL head (spatial learned embeddings → linear → LayerNorm → tanh), the heads' features to the logit.

    :param image_keys: Observation keys of the cameras it looks at
    :param image_size: Height and width of the images
    :param threshold: Probability above which a frame counts as success
    :param backbone: None for the CNN, or one of :data:`silri_envs.backbones.BACKBONE_STAGES`
    :param backbone_weights: A torchvision-layout ``.pth`` state dict of the backbone; None keeps its random
        initialisation (saved with the classifier either way)
    :param head_dim: Features per camera after the backbone's head
    """

    def __init__(
        self,
        image_keys: Sequence[str],
        image_size: int,
        threshold: float = 0.5,
        backbone: str | None = None,
        backbone_weights: str | None = None,
        head_dim: int = 64,
    ):
        super().__init__()
        self.image_keys = list(image_keys)
        self.image_size = image_size
        self.threshold = threshold
        self.backbone_name = backbone
        self.head_dim = head_dim
        if backbone is None:
            channels = 3 * len(self.image_keys)
            self.net = nn.Sequential(
                nn.Conv2d(channels, 16, 5, stride=2),
                nn.ReLU(),
                nn.Conv2d(16, 32, 3, stride=2),
                nn.ReLU(),
                nn.Conv2d(32, 32, 3, stride=2),
                nn.ReLU(),
                nn.AdaptiveAvgPool2d(4),
                nn.Flatten(),
                nn.Linear(32 * 16, 64),
                nn.ReLU(),
                nn.Linear(64, 1),
            )
            return
        from silri_envs.backbones import ResNetBackbone, camera_head, load_backbone_weights

        self.backbone = ResNetBackbone(backbone)
        if backbone_weights is not None:
            load_backbone_weights(self.backbone, backbone_weights)
        self.backbone.eval().requires_grad_(False)
        with th.no_grad():
            map_shape = self.backbone(th.zeros(1, 3, image_size, image_size)).shape[1:]
        self.heads = nn.ModuleList([camera_head(map_shape, "spatial_learned_embeddings", head_dim) for _ in self.image_keys])
        self.logit = nn.Linear(head_dim * len(self.image_keys), 1)

    def train(self, mode: bool = True) -> "SuccessClassifier":
        super().train(mode)
        if self.backbone_name is not None:
            self.backbone.eval()  # frozen: its BatchNorm statistics stay the loaded ones
        return self

    @th.no_grad()
    def encode(self, images: th.Tensor, batch_size: int = 256) -> th.Tensor:
        """
        :param images: Stacked frames (batch, 3·cameras, H, W) in [0, 1] (:meth:`stack`)
        :param batch_size: Frames per backbone pass
        :return: What the trainable part reads: the frozen backbone's feature maps, one per camera, stacked along a
            new dimension (batch, cameras, C, h, w); the images themselves for the CNN
        """
        if self.backbone_name is None:
            return images
        cameras = images.unflatten(1, (len(self.image_keys), 3))
        maps = [
            self.backbone(chunk.flatten(0, 1)).unflatten(0, (len(chunk), len(self.image_keys)))
            for chunk in cameras.split(batch_size)
        ]
        return th.cat(maps)

    def head(self, encoded: th.Tensor) -> th.Tensor:
        """:param encoded: :meth:`encode`'s output; :return: The success logit per frame"""
        if self.backbone_name is None:
            return self.net(encoded).squeeze(-1)
        features = [head(encoded[:, index]) for index, head in enumerate(self.heads)]
        return self.logit(th.cat(features, dim=1)).squeeze(-1)

    def stack(self, frames: dict[str, np.ndarray]) -> th.Tensor:
        """
        :param frames: key → uint8 images of shape (batch, 3, H, W) or (3, H, W)
        :return: Float tensor (batch, 3·keys, H, W) in [0, 1]
        """
        arrays = [np.asarray(frames[key]) for key in self.image_keys]
        stacked = np.concatenate([a[None] if a.ndim == 3 else a for a in arrays], axis=1)
        return th.as_tensor(stacked, dtype=th.float32) / 255.0

    def forward(self, images: th.Tensor) -> th.Tensor:
        return self.head(self.encode(images))

    @th.no_grad()
    def success_probability(self, frames: dict[str, np.ndarray]) -> np.ndarray:
        """
        :param frames: key → uint8 images
        :return: Success probability per frame
        """
        self.eval()
        return th.sigmoid(self(self.stack(frames))).numpy()

    def predict(self, frames: dict[str, np.ndarray]) -> np.ndarray:
        """
        :param frames: key → uint8 images
        :return: Whether each frame is a success
        """
        return self.success_probability(frames) > self.threshold

    def save(self, path: str | pathlib.Path) -> None:
        """:param path: File to write the weights and settings to"""
        th.save(
            {
                "state_dict": self.state_dict(),
                "image_keys": self.image_keys,
                "image_size": self.image_size,
                "threshold": self.threshold,
                "backbone": self.backbone_name,
                "head_dim": self.head_dim,
            },
            path,
        )

    @classmethod
    def load(cls, path: str | pathlib.Path) -> "SuccessClassifier":
        """
        :param path: File written by :meth:`save`
        :return: The classifier
        """
        # weights_only: a classifier file cannot run code when it is read (it holds tensors, strings and numbers only).
        data = th.load(path, weights_only=True)
        # Files from before the backbone option hold the CNN.
        classifier = cls(
            data["image_keys"], data["image_size"], data["threshold"], data.get("backbone"), head_dim=data.get("head_dim", 64)
        )
        classifier.load_state_dict(data["state_dict"])
        return classifier


class LabelBuffer:
    """
    Labelled frames for the classifier: the initial labelled set plus every correction made online.

    :param image_keys: Camera keys stored per frame
    """

    def __init__(self, image_keys: Sequence[str]):
        self.image_keys = list(image_keys)
        self.frames: dict[str, list[np.ndarray]] = {key: [] for key in self.image_keys}
        self.labels: list[bool] = []
        self.n_corrections = 0

    def __len__(self) -> int:
        return len(self.labels)

    def add(self, observation: dict[str, Any], label: bool, correction: bool = False) -> None:
        """
        :param observation: An observation holding the camera keys
        :param label: Whether it shows success
        :param correction: Whether this label corrects a mistake of the classifier
        """
        for key in self.image_keys:
            self.frames[key].append(np.asarray(observation[key]).copy())
        self.labels.append(bool(label))
        self.n_corrections += int(correction)

    def arrays(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """:return: Frames (key → stacked images) and labels"""
        return {key: np.stack(values) for key, values in self.frames.items()}, np.asarray(self.labels)


def random_shift(images: th.Tensor, shift: int, generator: th.Generator) -> th.Tensor:
    """
    Shift each image by up to ``shift`` pixels in each direction, padding by replicating the border.

    :param images: Float images (batch, C, H, W)
    :param shift: Largest shift in pixels
    :param generator: Random generator
    :return: Shifted images of the same shape
    """
    if shift == 0:
        return images
    height, width = images.shape[-2:]
    padded = th.nn.functional.pad(images, (shift, shift, shift, shift), mode="replicate")
    offsets = th.randint(0, 2 * shift + 1, (len(images), 2), generator=generator)
    return th.stack([padded[i, :, y : y + height, x : x + width] for i, (y, x) in enumerate(offsets.tolist())])


def train_classifier(
    classifier: SuccessClassifier,
    frames: dict[str, np.ndarray],
    labels: np.ndarray,
    epochs: int = 30,
    batch_size: int = 64,
    learning_rate: float = 1e-3,
    shift: int = 4,
    seed: int = 0,
) -> float:
    """
    Fit the classifier by binary cross-entropy, with the positive class reweighted to balance the rare
    success frames. With a frozen backbone each frame passes it once (:meth:`SuccessClassifier.encode`) and the heads
    train on those maps; there are no pixels left to shift, so ``shift`` applies to the CNN only.

    :param classifier: The classifier to train (in place)
    :param frames: key → uint8 images of shape (N, 3, H, W)
    :param labels: N booleans
    :param epochs: Passes over the data
    :param batch_size: Minibatch size
    :param learning_rate: Adam learning rate
    :param shift: Largest random image shift in pixels (augmentation against overfitting a few frames)
    :param seed: Seed of the minibatch order and the shifts
    :return: The last epoch's mean loss
    """
    labels = np.asarray(labels, dtype=bool)
    if labels.all() or not labels.any():
        raise ValueError("the classifier needs both success and failure frames to learn from")
    images = classifier.stack(frames)
    encoded = classifier.encode(images)
    if classifier.backbone_name is not None:
        shift = 0
    targets = th.as_tensor(labels, dtype=th.float32)
    positive_weight = th.tensor((~labels).sum() / labels.sum(), dtype=th.float32)
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=positive_weight)
    optimizer = th.optim.Adam([p for p in classifier.parameters() if p.requires_grad], lr=learning_rate)
    generator = th.Generator().manual_seed(seed)
    classifier.train()
    epoch_loss = 0.0
    for _ in range(epochs):
        order = th.randperm(len(targets), generator=generator)
        losses = []
        for start in range(0, len(order), batch_size):
            index = order[start : start + batch_size]
            loss = loss_fn(classifier.head(random_shift(encoded[index], shift, generator)), targets[index])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
        epoch_loss = float(np.mean(losses))
    classifier.eval()
    return epoch_loss


def error_rates(classifier: SuccessClassifier, frames: dict[str, np.ndarray], labels: np.ndarray) -> dict[str, float]:
    """
    :param classifier: The classifier
    :param frames: key → uint8 images
    :param labels: True success per frame
    :return: False-positive rate (among failures) and false-negative rate (among successes)
    """
    labels = np.asarray(labels, dtype=bool)
    predicted = classifier.predict(frames)
    return {
        "false_positive_rate": float(np.mean(predicted[~labels])) if (~labels).any() else 0.0,
        "false_negative_rate": float(np.mean(~predicted[labels])) if labels.any() else 0.0,
    }


def collect_labelled_frames(
    env: Any, n_episodes: int, image_keys: Sequence[str], seed: int = 0, stop: Callable[[], bool] | None = None
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """
    Run episodes of ``env`` (its copilot drives, the robot's own command is zero) and label every frame
    with the env's success (the simulator's, or the person's label keys through ``OperatorSuccess``).

    :param env: An image task with a copilot
    :param n_episodes: Episodes to run
    :param image_keys: Camera keys to keep
    :param seed: Seed of the first reset
    :param stop: Asked after every step: True ends the collection there, keeping every frame labelled so far
    :return: Frames and labels
    """
    buffer = LabelBuffer(image_keys)
    idle = np.zeros(env.action_space.shape, dtype=np.float32)
    for episode in range(n_episodes):
        env.reset(seed=seed + episode)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(idle)
            buffer.add(obs, bool(info[IS_SUCCESS]))
            done = terminated or truncated
            if stop is not None and stop():
                return buffer.arrays()
    return buffer.arrays()


def save_labelled_frames(path: pathlib.Path, frames: dict[str, np.ndarray], labels: np.ndarray) -> None:
    """Write labelled frames as arrays (no pickle), through a temporary file renamed into place."""
    temporary = path.with_name(f".{path.name}.partial.npz")
    np.savez_compressed(temporary, labels=labels, **{f"frames/{key}": value for key, value in frames.items()})
    os.replace(temporary, path)


def append_labelled_frames(path: pathlib.Path, frames: dict[str, np.ndarray], labels: np.ndarray) -> int:
    """
    Add labelled frames to those ``path`` already holds (a second labelling session), or start the file.

    :return: How many frames the file held before
    :raises ValueError: If the file's cameras or image size differ from these frames' (nothing is written then)
    """
    if not path.exists():
        save_labelled_frames(path, frames, labels)
        return 0
    held, held_labels = load_labelled_frames(path)
    if set(held) != set(frames) or any(held[key].shape[1:] != frames[key].shape[1:] for key in frames):
        shapes = {key: value.shape[1:] for key, value in held.items()}
        new = {key: value.shape[1:] for key, value in frames.items()}
        raise ValueError(
            f"{path} holds frames of {shapes}, this session's are {new}: label into another --output, or use the same "
            "--image-keys and --image-size"
        )
    merged = {key: np.concatenate([held[key], frames[key]]) for key in frames}
    save_labelled_frames(path, merged, np.concatenate([held_labels, labels]))
    return len(held_labels)


def load_labelled_frames(path: pathlib.Path) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """:return: The frames and labels :func:`save_labelled_frames` wrote"""
    with np.load(path, allow_pickle=False) as saved:
        frames = {name.split("/", 1)[1]: saved[name] for name in saved.files if name.startswith("frames/")}
        return frames, saved["labels"]


def main(argv: list[str] | None = None) -> None:
    import gymnasium as gym

    parser = argparse.ArgumentParser(description="Train a success classifier from labelled frames of a task.")
    parser.add_argument("--env-id", default="silri/FetchReachImage-v0")
    parser.add_argument("--profile", default="unskilled")
    parser.add_argument("--episodes", type=positive_int, default=20)
    parser.add_argument("--image-size", type=positive_int, default=84)
    parser.add_argument("--image-keys", nargs="+", default=["side_image"])
    parser.add_argument("--epochs", type=positive_int, default=30)
    parser.add_argument("--output", type=pathlib.Path, default=pathlib.Path("success_classifier.pt"))
    parser.add_argument("--frames", type=pathlib.Path, help="train on labelled frames saved earlier (.frames.npz)")
    parser.add_argument(
        "--device",
        default="simulated",
        choices=["simulated", "keyboard", "gamepad", "spacemouse"],
        help="who labels: the simulated human's task success, or a person on a real arm (success / failure keys)",
    )
    parser.add_argument(
        "--env-kwargs", nargs="*", default=[], help="the env's keyword arguments: key:value pairs or one JSON object"
    )
    args = parser.parse_args(argv)
    try:
        env_kwargs = keyword_arguments(args.env_kwargs)
    except argparse.ArgumentTypeError as error:
        parser.error(str(error))
    if args.frames is not None:
        frames, labels = load_labelled_frames(args.frames)
    else:
        if args.device == "simulated":
            env = gym.make(
                args.env_id,
                copilot_profile=args.profile,
                gating="always",
                image_size=args.image_size,
                reward_mode="env",
                **env_kwargs,
            )
        else:
            # A person drives the arm (engaged) and labels each episode's success with the device's keys; the arm's
            # cameras give the frames (their size is the env's image_size).
            env = gym.make(args.env_id, copilot_device=args.device, image_size=args.image_size, **env_kwargs)
        # Ctrl-C or SIGTERM ends the collection after the current step; the frames labelled so far are saved.
        interrupts.install("keeping the labelled frames, saving them after the current step")
        frames, labels = collect_labelled_frames(
            env, args.episodes, args.image_keys, stop=lambda: interrupts.requested() is not None
        )
        env.close()
        saved = args.output.with_suffix(".frames.npz")
        # A second session into the same file adds its frames to the first's: a person's labels are never replaced.
        try:
            before = append_labelled_frames(saved, frames, labels)
        except ValueError as error:
            aside = next(
                path
                for number in itertools.count(2)
                if not (path := saved.with_name(f"{saved.name.removesuffix('.frames.npz')}.{number}.frames.npz")).exists()
            )
            save_labelled_frames(aside, frames, labels)
            raise SystemExit(f"silri_envs.classifier: {error}; this session's {len(labels)} frames are in {aside}") from None
        if before:
            print(f"silri_envs.classifier: {len(labels)} labelled frames added to the {before} already in {saved}")
            frames, labels = load_labelled_frames(saved)
        signum = interrupts.requested()
        if signum is not None:
            print(
                f"silri_envs.classifier: stopped by {signal.Signals(signum).name}: {len(labels)} labelled frames saved in "
                f"{saved}; train on them with --frames {saved}"
            )
            raise SystemExit(128 + signum)
    classifier = SuccessClassifier(args.image_keys, args.image_size)
    loss = train_classifier(classifier, frames, labels, epochs=args.epochs)
    classifier.save(args.output)
    print(f"trained on {len(labels)} frames ({int(labels.sum())} successes), final loss {loss:.3f}: {args.output}")


if __name__ == "__main__":
    main()
