"""How long one action takes on the robot computer: the trained actor through SB3's ``predict``, the exported
TorchScript module and the ONNX model under onnxruntime, one observation at a time, side by side in one process.

    python benchmarks/export_latency.py --calls 2000 --output benchmarks/results/export_latency.json

Each backend's actions are compared with ``predict``'s on every call (the largest difference is reported); the figures
are the per-call wall time (median, p99) after a warm-up, with one torch and one onnxruntime thread, as a control loop
runs.
"""

import argparse
import json
import pathlib
import platform
import tempfile
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th


def _timed(function: Any, observations: list[Any], warmup: int = 100) -> tuple[np.ndarray, list[np.ndarray]]:
    for obs in observations[:warmup]:
        function(obs)
    seconds, actions = [], []
    for obs in observations:
        started = time.perf_counter()
        actions.append(np.asarray(function(obs)).reshape(-1))
        seconds.append(time.perf_counter() - started)
    return np.array(seconds), actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--env-id", default="silri/FetchPickAndPlace-v0")
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()

    import onnxruntime

    import silri_envs  # noqa: F401
    from sb3_silri import SiLRI
    from sb3_silri.export import export_onnx, export_torchscript

    th.set_num_threads(1)
    env = gym.make(args.env_id, copilot_profile=None)
    # The networks of the configs ([256, 256], LayerNorm + SiLU, the discrete gripper head): the sizes that decide
    # the latency; untrained weights compute as fast as trained ones.
    model = SiLRI("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[256, 256], discrete_gripper=True), seed=0)
    rng = np.random.default_rng(0)
    observations = [
        {key: rng.normal(size=space.shape).astype(space.dtype) for key, space in env.observation_space.spaces.items()}
        for _ in range(args.calls)
    ]
    with tempfile.TemporaryDirectory() as folder:
        onnx_path, script_path = f"{folder}/actor.onnx", f"{folder}/actor.pt"
        actor = export_onnx(model, onnx_path)
        export_torchscript(model, script_path)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        session = onnxruntime.InferenceSession(onnx_path, options, providers=["CPUExecutionProvider"])
        scripted = th.jit.load(script_path)

        def sb3(obs: dict[str, np.ndarray]) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

        def onnx(obs: dict[str, np.ndarray]) -> np.ndarray:
            return session.run(None, {key: obs[key][None] for key in actor.keys})[0]

        def torchscript(obs: dict[str, np.ndarray]) -> np.ndarray:
            with th.no_grad():
                return scripted(*[th.as_tensor(obs[key][None]) for key in actor.keys]).numpy()

        results, reference = {}, None
        for name, function in (("sb3_predict", sb3), ("torchscript", torchscript), ("onnxruntime", onnx)):
            seconds, actions = _timed(function, observations)
            if reference is None:
                reference = actions
            largest = float(max(np.abs(a - b).max() for a, b in zip(actions, reference, strict=True)))
            results[name] = {
                "median_ms": float(np.median(seconds) * 1e3),
                "p99_ms": float(np.percentile(seconds, 99) * 1e3),
                "largest_difference_from_predict": largest,
            }
            print(f"{name:12s} median {results[name]['median_ms']:.3f} ms  p99 {results[name]['p99_ms']:.3f} ms  "
                  f"largest |Δa| from predict {largest:.1e}")  # fmt: skip
    for name in ("torchscript", "onnxruntime"):
        results[name]["speedup_over_predict"] = results["sb3_predict"]["median_ms"] / results[name]["median_ms"]
    record = {
        "env_id": args.env_id,
        "calls": args.calls,
        "threads": 1,
        "machine": {"processor": platform.processor() or platform.machine(), "python": platform.python_version()},
        "versions": {"torch": th.__version__, "onnxruntime": onnxruntime.__version__},
        "results": results,
    }
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(record, indent=2))
        print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
