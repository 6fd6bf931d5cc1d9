"""Learning from cameras as HIL-SERL does: a pretrained ResNet backbone, frozen by default, a small trainable pooling
head per camera, proprioception concatenated; and DrQ's random shift on the learner's image batches.

The backbones are torchvision's ResNet layout written out here (``conv1``, ``bn1``, ``layer1`` … ``layer4``), so a
torchvision ``resnet18`` state dict loads as it is: ``torch.save(torchvision.models.resnet18(weights="DEFAULT")
.state_dict(), "resnet18.pth")`` on a machine with torchvision and network access, then
``backbone_weights="resnet18.pth"``. ResNet-10 is HIL-SERL's encoder: one basic block per stage, GroupNorm with 4
groups, and Flax's "SAME" padding where a 3×3 convolution or the max pool has stride 2 (one row and column of padding
after the image, none before, where PyTorch pads one on each side). Its published weights are a Flax parameter pickle
(``resnet10_params.pkl`` of HIL-SERL's release): :func:`convert_hil_serl_resnet10` writes them into this layout,
``python -m sb3_silri.common.vision resnet10_params.pkl resnet10.pth`` on the command line.
"""

import math
import pathlib
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from torch.nn import functional as F

#: Blocks per stage of each backbone (torchvision's resnet18; HIL-SERL's ResNet-10).
BACKBONE_STAGES = {"resnet18": (2, 2, 2, 2), "resnet10": (1, 1, 1, 1)}
#: Each backbone's normalisation layers, as published: torchvision trains resnet18 with BatchNorm, HIL-SERL's
#: ResNet-10 uses GroupNorm.
BACKBONE_NORMS = {"resnet18": "batch", "resnet10": "group"}
#: ImageNet's channel statistics, which every ImageNet-pretrained backbone expects its inputs standardised with.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
POOLINGS = ("spatial_learned_embeddings", "spatial_softmax")


#: How each backbone pads its strided 3×3 convolutions and its max pool: PyTorch's symmetric padding (torchvision's
#: resnet18) or Flax's "SAME" (HIL-SERL's ResNet-10), which the published weights were trained with.
BACKBONE_PADDING = {"resnet18": "symmetric", "resnet10": "same"}


def same_padding(x: th.Tensor, kernel: int, stride: int, value: float = 0.0) -> th.Tensor:
    """
    TensorFlow's and Flax's "SAME" padding: the output has ⌈size / stride⌉ rows and columns, and the odd row or column
    of padding goes after the image.

    :param x: Feature maps (batch, channels, H, W)
    :param kernel: The window's size
    :param stride: Its stride
    :param value: What pads (−inf before a max pool)
    :return: The padded maps
    """
    pads = []
    for size in (x.shape[-1], x.shape[-2]):
        total = max((math.ceil(size / stride) - 1) * stride + kernel - size, 0)
        pads += [total // 2, total - total // 2]
    return F.pad(x, pads, value=value)


class SameConv2d(nn.Conv2d):
    """A bias-free convolution with Flax's "SAME" padding (:func:`same_padding`); torchvision's parameter names."""

    def __init__(self, in_channels: int, out_channels: int, kernel: int, stride: int):
        super().__init__(in_channels, out_channels, kernel, stride, 0, bias=False)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return super().forward(same_padding(x, self.kernel_size[0], self.stride[0]))


def _conv3x3(in_channels: int, channels: int, stride: int, padding: str) -> nn.Conv2d:
    if padding == "same":
        return SameConv2d(in_channels, channels, 3, stride)
    return nn.Conv2d(in_channels, channels, 3, stride, 1, bias=False)


def _norm(kind: str, channels: int) -> nn.Module:
    # GroupNorm with 4 groups, as HIL-SERL's ResNet-10 (its parameters keep BatchNorm's names: weight, bias).
    return nn.BatchNorm2d(channels) if kind == "batch" else nn.GroupNorm(4, channels)


class BasicBlock(nn.Module):
    """ResNet's basic block (two 3×3 convolutions and a skip), torchvision's parameter names."""

    def __init__(self, in_channels: int, channels: int, stride: int, norm: str, padding: str = "symmetric"):
        super().__init__()
        self.conv1 = _conv3x3(in_channels, channels, stride, padding)
        self.bn1 = _norm(norm, channels)
        self.conv2 = _conv3x3(channels, channels, 1, padding)
        self.bn2 = _norm(norm, channels)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(nn.Conv2d(in_channels, channels, 1, stride, bias=False), _norm(norm, channels))

    def forward(self, x: th.Tensor) -> th.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + (x if self.downsample is None else self.downsample(x)))


class ResNetBackbone(nn.Module):
    """
    A ResNet up to its last stage (no global pooling, no classifier): images in, a feature map out.

    :param architecture: One of :data:`BACKBONE_STAGES`
    """

    def __init__(self, architecture: str = "resnet10"):
        super().__init__()
        if architecture not in BACKBONE_STAGES:
            raise ValueError(f"backbone must be one of {sorted(BACKBONE_STAGES)}, got {architecture!r}")
        norm, padding = BACKBONE_NORMS[architecture], BACKBONE_PADDING[architecture]
        self.architecture = architecture
        self.padding = padding
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = _norm(norm, 64)
        stages, in_channels = [], 64
        for index, blocks in enumerate(BACKBONE_STAGES[architecture]):
            channels = 64 * 2**index
            stage = [BasicBlock(in_channels, channels, 1 if index == 0 else 2, norm, padding)]
            stage += [BasicBlock(channels, channels, 1, norm, padding) for _ in range(blocks - 1)]
            stages.append(nn.Sequential(*stage))
            in_channels = channels
        self.layer1, self.layer2, self.layer3, self.layer4 = stages
        self.out_channels = in_channels
        self.register_buffer("mean", th.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", th.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: th.Tensor) -> th.Tensor:
        """
        :param images: RGB images in [0, 1], shape (batch, 3, H, W)
        :return: The last stage's feature map, (batch, out_channels, ⌈H/32⌉, ⌈W/32⌉)
        """
        x = F.relu(self.bn1(self.conv1((images - self.mean) / self.std)))
        same = self.padding == "same"
        x = F.max_pool2d(same_padding(x, 3, 2, value=-math.inf), 3, 2) if same else F.max_pool2d(x, 3, 2, 1)
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


def load_backbone_weights(backbone: ResNetBackbone, path: str | pathlib.Path) -> None:
    """
    Load a torchvision-layout state dict (a classifier's ``fc.*`` entries are ignored).

    :param backbone: The backbone to fill
    :param path: A ``.pth`` file of ``torch.save(state_dict)``
    :raises FileNotFoundError: If there is no such file
    :raises ValueError: If the file's parameters do not fit the backbone (named, with the fix)
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"backbone weights {path} do not exist: give the .pth file of a {backbone.architecture} state dict"
        )
    state = th.load(path, map_location="cpu", weights_only=True)
    state = {key: value for key, value in state.items() if not key.startswith("fc.")}
    expected = backbone.state_dict()
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    wrong_shape = sorted(key for key in set(expected) & set(state) if expected[key].shape != state[key].shape)
    if missing or unexpected or wrong_shape:
        raise ValueError(
            f"{path} is not a {backbone.architecture} state dict in torchvision's layout: missing {missing[:3]}, "
            f"unexpected {unexpected[:3]}, wrong shape {wrong_shape[:3]}; pass the weights of the same architecture"
        )
    backbone.load_state_dict(state)


def convert_hil_serl_resnet10(params: dict[str, Any]) -> dict[str, th.Tensor]:
    """
    HIL-SERL's ResNet-10 parameters (the Flax tree of ``resnetv1-10``: ``conv_init``, ``norm_init``,
    ``ResNetBlock_0`` … ``ResNetBlock_3`` with ``Conv_0``, ``MyGroupNorm_0``, ``Conv_1``, ``MyGroupNorm_1`` and, where
    the width changes, ``conv_proj`` and ``norm_proj``) as a state dict of ``ResNetBackbone("resnet10")``.
    Flax stores a convolution's kernel as (H, W, in, out), PyTorch as (out, in, H, W); GroupNorm's ``scale`` is
    PyTorch's ``weight``.

    :param params: The tree (nested dicts of arrays), the encoder's subtree or one holding it under ``params``
    :return: The state dict, for ``torch.save`` and then ``backbone_weights=``
    :raises ValueError: If the tree is not a ResNet-10's (named, with what was found)
    """
    tree = params.get("params", params)
    if "conv_init" not in tree:
        found = sorted(tree)[:6]
        raise ValueError(f"not HIL-SERL's ResNet-10 parameters: no 'conv_init' among {found}; pass its encoder's tree")

    def kernel(node: dict[str, Any]) -> th.Tensor:
        return th.as_tensor(np.asarray(node["kernel"], dtype=np.float32)).permute(3, 2, 0, 1).contiguous()

    def norm(prefix: str, node: dict[str, Any]) -> dict[str, th.Tensor]:
        return {
            f"{prefix}.weight": th.as_tensor(np.asarray(node["scale"], dtype=np.float32)),
            f"{prefix}.bias": th.as_tensor(np.asarray(node["bias"], dtype=np.float32)),
        }

    state = {"conv1.weight": kernel(tree["conv_init"]), **norm("bn1", tree["norm_init"])}
    for index in range(4):
        block, prefix = tree[f"ResNetBlock_{index}"], f"layer{index + 1}.0"
        state[f"{prefix}.conv1.weight"] = kernel(block["Conv_0"])
        state.update(norm(f"{prefix}.bn1", block["MyGroupNorm_0"]))
        state[f"{prefix}.conv2.weight"] = kernel(block["Conv_1"])
        state.update(norm(f"{prefix}.bn2", block["MyGroupNorm_1"]))
        if "conv_proj" in block:
            state[f"{prefix}.downsample.0.weight"] = kernel(block["conv_proj"])
            state.update(norm(f"{prefix}.downsample.1", block["norm_proj"]))
    return state


class SpatialLearnedEmbeddings(nn.Module):
    """
    HIL-SERL's pooling: ``num_features`` learned spatial maps per channel, each summed against the feature map, so
    the head keeps where things are (global average pooling would not).

    :param channels: Channels of the feature map
    :param height: Its height
    :param width: Its width
    :param num_features: Learned maps per channel
    """

    def __init__(self, channels: int, height: int, width: int, num_features: int = 8):
        super().__init__()
        self.kernel = nn.Parameter(th.randn(channels, height, width, num_features) / math.sqrt(channels * height * width))
        self.out_features = channels * num_features

    def forward(self, features: th.Tensor) -> th.Tensor:
        return th.einsum("bchw,chwf->bcf", features, self.kernel).flatten(1)


class SpatialSoftmax(nn.Module):
    """Each channel's expected (x, y) position under a softmax over its map: two keypoint coordinates per channel."""

    def __init__(self, channels: int, height: int, width: int):
        super().__init__()
        ys, xs = th.meshgrid(th.linspace(-1, 1, height), th.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("grid", th.stack([xs.flatten(), ys.flatten()], dim=1), persistent=False)
        self.out_features = 2 * channels

    def forward(self, features: th.Tensor) -> th.Tensor:
        attention = th.softmax(features.flatten(2), dim=-1)
        return (attention @ self.grid).flatten(1)


def camera_head(feature_map_shape: tuple[int, ...], pooling: str, bottleneck_dim: int) -> nn.Sequential:
    """
    :param feature_map_shape: (channels, height, width) of the backbone's feature map
    :param pooling: One of :data:`POOLINGS`
    :param bottleneck_dim: Features out
    :return: HIL-SERL's trainable head over a camera's feature map: pooling → linear → LayerNorm → tanh
    """
    if pooling not in POOLINGS:
        raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")
    channels, height, width = (int(size) for size in feature_map_shape)
    pool = (
        SpatialLearnedEmbeddings(channels, height, width)
        if pooling == "spatial_learned_embeddings"
        else SpatialSoftmax(channels, height, width)
    )
    return nn.Sequential(pool, nn.Linear(pool.out_features, bottleneck_dim), nn.LayerNorm(bottleneck_dim), nn.Tanh())


def proprioception(observation_space: spaces.Dict, camera_keys: list[str]) -> tuple[list[str], int]:
    """:return: The keys that are not cameras (flattened and concatenated by the extractors), and their total size"""
    keys = [key for key in observation_space.spaces if key not in camera_keys]
    return keys, sum(int(math.prod(observation_space[key].shape)) for key in keys)


def feature_map_keys(observation_space: spaces.Space) -> list[str]:
    """:return: The keys of a Dict space that hold cached feature maps (float, channels × height × width)"""
    if not isinstance(observation_space, spaces.Dict):
        return []
    return [
        key
        for key, space in observation_space.spaces.items()
        if isinstance(space, spaces.Box) and len(space.shape) == 3 and np.issubdtype(space.dtype, np.floating)
    ]


class PretrainedImageExtractor(BaseFeaturesExtractor):
    """
    Features of dict observations: each camera key through a ResNet backbone (one shared by all cameras, or one per
    camera) and a trainable head (pooling → linear → LayerNorm → tanh, as HIL-SERL's encoder), every other key
    flattened and concatenated (proprioception). For ``policy_kwargs=dict(features_extractor_class=
    PretrainedImageExtractor, features_extractor_kwargs=dict(...))``.

    Frozen (the default), the backbone has no gradient and no optimizer state and stays in eval mode (its BatchNorm
    statistics do not move when the policy trains); the heads train.

    :param observation_space: A Dict space with at least one image key (uint8, channels first)
    :param backbone: One of :data:`BACKBONE_STAGES`
    :param backbone_weights: A torchvision-layout ``.pth`` state dict of the backbone; None keeps the random
        initialisation (this machine cannot download ImageNet weights; see the module's docstring)
    :param freeze_backbone: Whether the backbone stays as loaded
    :param share_backbone: One backbone for every camera (else one each)
    :param pooling: One of :data:`POOLINGS`
    :param bottleneck_dim: Features per camera after the head
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        backbone: str = "resnet10",
        backbone_weights: str | None = None,
        freeze_backbone: bool = True,
        share_backbone: bool = True,
        pooling: str = "spatial_learned_embeddings",
        bottleneck_dim: int = 256,
    ):
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError("PretrainedImageExtractor needs Dict observations (camera keys and proprioception)")
        if pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")
        camera_keys = image_keys(observation_space)
        if not camera_keys:
            raise ValueError("PretrainedImageExtractor found no image key (uint8, 3 channels first) in the observations")
        state_keys, state_dim = proprioception(observation_space, camera_keys)
        super().__init__(observation_space, features_dim=len(camera_keys) * bottleneck_dim + state_dim)
        self.image_keys, self.state_keys = camera_keys, state_keys
        self.freeze_backbone = freeze_backbone
        names = ["shared"] if share_backbone else camera_keys
        self.backbones = nn.ModuleDict({name: ResNetBackbone(backbone) for name in names})
        for module in self.backbones.values():
            # Eval mode from the start: the shape probe below must not move BatchNorm's statistics either.
            module.eval()
            if backbone_weights is not None:
                load_backbone_weights(module, backbone_weights)
            if freeze_backbone:
                module.requires_grad_(False)
        heads = {}
        for key in camera_keys:
            _, height, width = observation_space[key].shape
            with th.no_grad():
                feature_map = self._backbone(key)(th.zeros(1, 3, height, width))
            heads[key] = camera_head(feature_map.shape[1:], pooling, bottleneck_dim)
        self.heads = nn.ModuleDict(heads)
        self.train(True)

    def _backbone(self, key: str) -> ResNetBackbone:
        return self.backbones["shared" if "shared" in self.backbones else key]  # type: ignore[return-value]

    def train(self, mode: bool = True) -> "PretrainedImageExtractor":
        super().train(mode)
        if self.freeze_backbone:
            # A frozen backbone is the loaded one: its BatchNorm statistics must not follow the robot's images.
            self.backbones.eval()
        return self

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        parts = []
        for key in self.image_keys:
            # SB3 has already scaled uint8 images to [0, 1] (normalize_images).
            if self.freeze_backbone:
                with th.no_grad():
                    feature_map = self._backbone(key)(observations[key])
            else:
                feature_map = self._backbone(key)(observations[key])
            parts.append(self.heads[key](feature_map))
        parts += [observations[key].flatten(1) for key in self.state_keys]
        return th.cat(parts, dim=1)


class CachedFeaturesExtractor(BaseFeaturesExtractor):
    """
    The trainable part of :class:`PretrainedImageExtractor` alone, for observations whose camera keys already hold the
    frozen backbone's feature maps (``silri_envs.wrappers.BackboneFeatures``): each frame then passes the backbone
    once, when the env produces it, and never again in the learner, whose networks (actor, critics and their targets,
    β, λ, each with its own extractor) would otherwise run it several times per batch. The buffers hold the maps
    (float16: fewer bytes than the uint8 frames for ResNet-10 at 84×84 and 128×128). DrQ's pixel shift cannot apply.

    :param observation_space: A Dict space with at least one feature-map key (:func:`feature_map_keys`)
    :param pooling: One of :data:`POOLINGS`
    :param bottleneck_dim: Features per camera after the head
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        pooling: str = "spatial_learned_embeddings",
        bottleneck_dim: int = 256,
    ):
        map_keys = feature_map_keys(observation_space)
        if not map_keys:
            raise ValueError(
                "CachedFeaturesExtractor found no feature-map key (float, channels × height × width): wrap the env in "
                "silri_envs.wrappers.BackboneFeatures, or use PretrainedImageExtractor on camera images"
            )
        state_keys, state_dim = proprioception(observation_space, map_keys)
        super().__init__(observation_space, features_dim=len(map_keys) * bottleneck_dim + state_dim)
        self.map_keys, self.state_keys = map_keys, state_keys
        self.heads = nn.ModuleDict(
            {key: camera_head(observation_space[key].shape, pooling, bottleneck_dim) for key in map_keys}
        )

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        parts = [self.heads[key](observations[key]) for key in self.map_keys]
        parts += [observations[key].flatten(1) for key in self.state_keys]
        return th.cat(parts, dim=1)


def random_shift(images: th.Tensor, pad: int = 4) -> th.Tensor:
    """
    DrQ's augmentation (also HIL-SERL's): pad each image by ``pad`` pixels, repeating its border, and crop it back at
    a random offset per image, i.e. shift it by up to ``pad`` pixels in each direction.

    :param images: Images, shape (batch, channels, H, W), any dtype
    :param pad: Largest shift in pixels
    :return: Shifted images of the same shape and dtype
    """
    batch, _, height, width = images.shape
    padded = F.pad(images.float(), (pad, pad, pad, pad), mode="replicate")
    offsets = th.randint(0, 2 * pad + 1, (batch, 2), device=images.device)
    rows = (th.arange(height, device=images.device)[None, :] + offsets[:, :1])[:, None, :, None]
    columns = (th.arange(width, device=images.device)[None, :] + offsets[:, 1:])[:, None, None, :]
    batch_index = th.arange(batch, device=images.device)[:, None, None, None]
    channel_index = th.arange(images.shape[1], device=images.device)[None, :, None, None]
    shifted = padded[batch_index, channel_index, rows, columns]
    return shifted.to(images.dtype)


def image_keys(observation_space: spaces.Space) -> list[str]:
    """:return: The camera keys of a Dict space, ``[""]`` for an image Box space, ``[]`` without images"""
    if isinstance(observation_space, spaces.Dict):
        return [key for key, space in observation_space.spaces.items() if is_image_space(space)]
    return [""] if is_image_space(observation_space) else []


def augment_observations(observations: Any, image_keys: list[str], pad: int) -> Any:
    """
    :param observations: A learner batch's observations (a tensor, or a dict of tensors)
    :param image_keys: The keys to shift (a Box image observation is shifted as a whole when the list holds ``""``)
    :param pad: Largest shift in pixels
    :return: The observations with each image key shifted independently per sample
    """
    if isinstance(observations, dict):
        return {key: random_shift(value, pad) if key in image_keys else value for key, value in observations.items()}
    return random_shift(observations, pad) if "" in image_keys else observations


def main(argv: list[str] | None = None) -> None:
    """Convert HIL-SERL's published ResNet-10 weights: ``python -m sb3_silri.common.vision <params.pkl> <out.pth>``."""
    import argparse

    from sb3_silri.common.safe_pickle import load_array_tree

    parser = argparse.ArgumentParser(description="Convert HIL-SERL's ResNet-10 Flax parameters into a .pth state dict.")
    parser.add_argument(
        "params",
        type=pathlib.Path,
        help="resnet10_params.pkl of HIL-SERL's release (read as a tree of arrays; a pickle naming anything else is refused)",
    )
    parser.add_argument("output", type=pathlib.Path)
    args = parser.parse_args(argv)
    params = load_array_tree(args.params)
    state = convert_hil_serl_resnet10(params)
    backbone = ResNetBackbone("resnet10")
    backbone.load_state_dict(state)
    th.save(state, args.output)
    print(f"{len(state)} tensors from {args.params} written to {args.output}: backbone_weights={str(args.output)!r}")


if __name__ == "__main__":
    main()
