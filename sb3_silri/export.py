"""A trained actor for a robot computer, outside the training stack: ONNX (onnxruntime, C++/ROS) and TorchScript.

The exported module is ``model.predict(obs, deterministic=True)`` in one graph: the normaliser's observation scaling
(its statistics frozen at export), the policy's deterministic action with the discrete gripper's command, and the
scaling to the env's action bounds. Dict observations are named inputs, one per key, in the space's order.

    from sb3_silri.export import export_onnx, export_torchscript
    export_onnx(model, "actor.onnx", vec_normalize=model.get_vec_normalize_env())
    # on the robot: onnxruntime.InferenceSession("actor.onnx").run(None, {"observation": ..., "desired_goal": ...})
"""

import contextlib
import copy
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn


class ExportableActor(nn.Module):
    """
    :param model: A trained model of this package (or any SB3 off-policy model with a Box action space)
    :param vec_normalize: The VecNormalize the model trained under, whose observation statistics the actor applies
        (None: observations go in as the model sees them)
    :raises ValueError: For observation spaces an exported graph cannot take (only Box and Dict of Box)
    """

    def __init__(self, model: BaseAlgorithm, vec_normalize: VecNormalize | None = None):
        super().__init__()
        observation_space, action_space = model.observation_space, model.action_space
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"export needs a Box action space, got {action_space}")
        boxes = observation_space.spaces if isinstance(observation_space, spaces.Dict) else {"observation": observation_space}
        for key, space in boxes.items():
            if not isinstance(space, spaces.Box):
                raise ValueError(f"export takes Box observations (and Dicts of them); {key!r} is {space}")
        self.dict_observation = isinstance(observation_space, spaces.Dict)
        self.keys = list(boxes)
        self.spaces = boxes
        self.policy = copy.deepcopy(model.policy).to("cpu").eval()
        self.squash_output = bool(self.policy.squash_output)
        self.register_buffer("low", th.as_tensor(action_space.low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(action_space.high, dtype=th.float32))
        # VecNormalize's (obs − mean) / sqrt(var + ε), clipped, per normalised key; in float64 as numpy computes it.
        self.normalised: list[str] = []
        self.clip_obs = float(vec_normalize.clip_obs) if vec_normalize is not None else 0.0
        if vec_normalize is not None and vec_normalize.norm_obs:
            statistics = vec_normalize.obs_rms if self.dict_observation else {"observation": vec_normalize.obs_rms}
            keys = vec_normalize.norm_obs_keys if self.dict_observation else ["observation"]
            for key in keys:
                stats = statistics[key]
                self.register_buffer(f"mean_{key}", th.as_tensor(stats.mean, dtype=th.float64))
                self.register_buffer(f"std_{key}", th.as_tensor(np.sqrt(stats.var + vec_normalize.epsilon), dtype=th.float64))
                self.normalised.append(key)

    def example_inputs(self, batch: int = 1) -> tuple[th.Tensor, ...]:
        """:return: Zeros of each input's shape and dtype (what tracing and ONNX export need)"""
        return tuple(th.as_tensor(np.zeros((batch, *self.spaces[key].shape), self.spaces[key].dtype)) for key in self.keys)

    def forward(self, *observations: th.Tensor) -> th.Tensor:
        """
        :param observations: One tensor per observation key (:attr:`keys`), each of shape (batch, the key's shape)
        :return: Actions in the env's units, shape (batch, action_dim)
        """
        inputs = dict(zip(self.keys, observations, strict=True))
        for key in self.normalised:
            scaled = (inputs[key].to(th.float64) - getattr(self, f"mean_{key}")) / getattr(self, f"std_{key}")
            inputs[key] = scaled.clamp(-self.clip_obs, self.clip_obs).to(th.float32)
        obs: Any = inputs if self.dict_observation else inputs["observation"]
        actions = self.policy._predict(obs, deterministic=True)
        if self.squash_output:
            return self.low + 0.5 * (actions + 1.0) * (self.high - self.low)
        return th.maximum(th.minimum(actions, self.high), self.low)


@contextlib.contextmanager
def _without_distribution_checks() -> Iterator[None]:
    # A SAC actor builds a torch Normal on the way to its mean; its argument checks branch on data, which a traced
    # graph cannot hold (and the mode needs none of them).
    before = th.distributions.Distribution._validate_args
    th.distributions.Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        th.distributions.Distribution.set_default_validate_args(before)


def export_torchscript(model: BaseAlgorithm, path: str, vec_normalize: VecNormalize | None = None) -> ExportableActor:
    """
    Trace the actor (:class:`ExportableActor`) and save it for ``torch.jit.load`` (Python or libtorch in C++).

    :param model: A trained model
    :param path: The ``.pt`` file to write
    :param vec_normalize: The normaliser the model trained under, or None
    :return: The traced module's source, for checks
    """
    actor = ExportableActor(model, vec_normalize)
    with th.no_grad(), _without_distribution_checks():
        traced = th.jit.trace(actor, actor.example_inputs(2), check_trace=False)
    th.jit.save(traced, path)
    return actor


def export_onnx(
    model: BaseAlgorithm, path: str, vec_normalize: VecNormalize | None = None, opset_version: int = 17
) -> ExportableActor:
    """
    Export the actor (:class:`ExportableActor`) to ONNX, with a dynamic batch dimension; inputs are named after the
    observation keys ("observation" for a Box), the output "action".

    :param model: A trained model
    :param path: The ``.onnx`` file to write
    :param vec_normalize: The normaliser the model trained under, or None
    :param opset_version: ONNX opset
    :return: The module that was exported
    """
    actor = ExportableActor(model, vec_normalize)
    dynamic_axes = {name: {0: "batch"} for name in [*actor.keys, "action"]}
    with th.no_grad(), _without_distribution_checks():
        th.onnx.export(
            actor,
            actor.example_inputs(2),
            path,
            input_names=actor.keys,
            output_names=["action"],
            dynamic_axes=dynamic_axes,
            opset_version=opset_version,
            dynamo=False,
        )
    return actor
