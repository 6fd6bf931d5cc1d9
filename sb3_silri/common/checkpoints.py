"""What a model needs to continue a run, written into and read from one checkpoint folder.

A checkpoint folder holds ``model.zip`` (networks, optimizers, hyperparameters), D_R (its filled rows as
``replay_buffer.npz``; SB3's pickle for a buffer class without that form), D_I (``intervention_buffer.npz``, for the
algorithms of this package), VecNormalize's running statistics (``vecnormalize.pkl``) and ``model_state.json`` (the
step count and the counters of :meth:`resumed_counters`). Runs write and read it through
:class:`sb3_silri.common.callbacks.HILCheckpointCallback`, which adds the run's own state (episode history, the
copilots' memory) and makes each checkpoint atomic; the distributed learner checkpoints through the same callback.
"""

import json
import os
import pickle
from typing import Any

from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_silri.common.buffers import read_buffer_npz, save_buffer_npz, writes_as_npz

MODEL_STATE = "model_state.json"


def save_model_checkpoint(model: OffPolicyAlgorithm, folder: str) -> None:
    """
    :param model: An off-policy model
    :param folder: An existing, empty folder
    """
    model.save(os.path.join(folder, "model.zip"))
    if writes_as_npz(model.replay_buffer):
        # The filled rows only, without pickle: SB3's pickle holds the whole capacity (524 MB for FetchPickAndPlace).
        save_buffer_npz(model.replay_buffer, os.path.join(folder, "replay_buffer.npz"))
    else:
        model.save_replay_buffer(os.path.join(folder, "replay_buffer.pkl"))
    if hasattr(model, "save_intervention_buffer"):
        model.save_intervention_buffer(os.path.join(folder, "intervention_buffer.npz"))
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        # Without its running statistics a resumed run would see differently scaled observations.
        vec_normalize.save(os.path.join(folder, "vecnormalize.pkl"))
    counters = model.resumed_counters() if hasattr(model, "resumed_counters") else {}
    with open(os.path.join(folder, MODEL_STATE), "w") as file:
        json.dump({"num_timesteps": model.num_timesteps, "counters": counters}, file)


def load_model_checkpoint(model: OffPolicyAlgorithm, folder: str) -> None:
    """
    :param model: The model to restore, built as the one that wrote the checkpoint
    :param folder: A checkpoint folder of :func:`save_model_checkpoint`
    :raises FileNotFoundError: If the model normalises observations but the folder has no statistics
    """
    model.set_parameters(os.path.join(folder, "model.zip"), exact_match=True, device=model.device)
    if os.path.exists(os.path.join(folder, "replay_buffer.npz")):
        read_buffer_npz(os.path.join(folder, "replay_buffer.npz"), model.replay_buffer, "replay buffer", "buffer_size")
    else:
        # An earlier checkpoint, or a buffer class without an .npz form: SB3's pickle, which this run wrote itself.
        model.load_replay_buffer(os.path.join(folder, "replay_buffer.pkl"))
    if hasattr(model, "load_intervention_buffer"):
        model.load_intervention_buffer(os.path.join(folder, "intervention_buffer.npz"))
    vec_normalize = model.get_vec_normalize_env()
    statistics = os.path.join(folder, "vecnormalize.pkl")
    if vec_normalize is not None and not os.path.exists(statistics):
        # Fresh statistics would feed the trained networks differently scaled observations, silently.
        raise FileNotFoundError(
            f"{folder} has no vecnormalize.pkl but this run normalises observations: resuming would continue on "
            f"fresh statistics; restore the file, or resume from another checkpoint"
        )
    if vec_normalize is not None:
        with open(statistics, "rb") as file:
            saved = pickle.load(file)
        vec_normalize.obs_rms, vec_normalize.ret_rms = saved.obs_rms, saved.ret_rms
    state: dict[str, Any]
    model_state = os.path.join(folder, MODEL_STATE)
    # Checkpoints written before model_state.json kept the same two entries in the run's state.json.
    with open(model_state if os.path.exists(model_state) else os.path.join(folder, "state.json")) as file:
        state = json.load(file)
    model.num_timesteps = state["num_timesteps"]
    for name, value in state["counters"].items():
        setattr(model, name, value)
