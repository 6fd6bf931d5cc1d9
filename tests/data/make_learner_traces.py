"""Fixed-seed learner traces of every algorithm: the losses and statistics of 30 learner steps, and the weights after.

``learner_traces.json`` beside this file was written by the reference learner path, the package at commit 57b5380
(before the fast path of issue 27), with this script run against that tree:

    git worktree add /tmp/reference 57b5380
    PYTHONPATH=/tmp/reference:/tmp/reference/envs python tests/data/make_learner_traces.py

The ``SiLRI`` trace was recorded again, with this script's :func:`trace` on the package's reference path
(``trace("SiLRI", {"fused": False})``), when the paper's constraint got one formula for its slack, d − (κσ̄β + c)
in the λ loss as in the logged statistic (issue 40; it had been d − κσ̄β − c, one rounding apart: 1.6·10⁻⁷ relative in
a weight's sum after 30 learner steps). The other traces are the reference commit's.

``test_fast_path.py`` runs :func:`trace` on the current package and compares. Bit-identity holds only on the machine
that wrote the file: the CPU picks the kernels' rounding (the first file, written on another host, differs from this
one's by up to 2·10⁻⁶ relative in a loss and 5·10⁻⁶ in a weight's sum after 30 learner steps). So each file records
:func:`machine`, and the bit-identical tests run where it matches; elsewhere they skip and name the command above,
and the within-tolerance tests still run.
"""

import json
import pathlib
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.logger import configure

#: Each traced setting: the algorithm's class name and its keyword arguments beside the shared ones.
SETTINGS: dict[str, tuple[str, dict[str, Any]]] = {
    "SiLRI": ("SiLRI", {}),
    "SiLRI-printed": ("SiLRI", {"preset": "printed"}),
    "HILSERL": ("HILSERL", {}),
    "HGDAgger": ("HGDAgger", {}),
    "ConRFT": ("ConRFT", {"offline_steps": 20}),
}
STEPS = 30


def machine() -> dict[str, str]:
    """:return: What decides a trace's rounding: the CPU (vendor, family, model, stepping), torch and its kernels, MuJoCo"""
    import mujoco

    fields = {}
    for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("vendor_id", "cpu family", "model", "stepping") and key.strip() not in fields:
            fields[key.strip()] = value.strip()
    cpu = " ".join(fields.get(key, "?") for key in ("vendor_id", "cpu family", "model", "stepping"))
    return {"cpu": cpu, "torch": th.__version__, "kernels": th.backends.cpu.get_cpu_capability(), "mujoco": mujoco.__version__}


def read_traces(path: pathlib.Path) -> tuple[dict[str, Any], bool]:
    """
    :param path: A file :func:`write_traces` wrote
    :return: Its traces, and whether this machine is the one that wrote them (only then can runs be bit-identical)
    """
    data = json.loads(path.read_text())
    return data["traces"], data["machine"] == machine()


def write_traces(path: pathlib.Path, traces: dict[str, Any]) -> None:
    """:param path: Where to write ``traces`` with this :func:`machine` beside them"""
    import sb3_silri

    path.write_text(json.dumps({"machine": machine(), "traces": traces}, indent=1, sort_keys=True))
    print(f"wrote {path} ({len(traces)} traces, {STEPS} learner steps each, package {sb3_silri.__file__})")


def _make_env() -> gym.Env:
    import silri_envs  # noqa: F401  (registers the Fetch ids)
    from silri_envs.wrappers import SparseRewardWrapper

    return SparseRewardWrapper(gym.make("FetchReach-v4"))


def trace(setting: str, optimizer_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    :param setting: A key of :data:`SETTINGS`
    :param optimizer_kwargs: The policy's optimizer arguments (None: the package's default)
    :return: :func:`trace_model` of the setting
    """
    class_name, kwargs = SETTINGS[setting]
    return trace_model(class_name, kwargs, optimizer_kwargs)


def trace_model(class_name: str, kwargs: dict[str, Any], optimizer_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    :param class_name: An algorithm of ``sb3_silri`` or ``sb3_silri.silri``
    :param kwargs: Its arguments beside the shared ones; ``preset`` names one of ``SILRI_PRESETS``
    :param optimizer_kwargs: The policy's optimizer arguments (None: the package's default)
    :return: Per learner step the ``train/`` scalars the step logged, and the float64 sum and sum of squares of
        every policy tensor after the last step
    """
    import sb3_silri
    import sb3_silri.silri
    from silri_envs.episodes import record_episodes
    from silri_envs.experts import FetchReachExpert

    th.manual_seed(0)
    th.set_num_threads(1)
    kwargs = dict(kwargs)
    if "preset" in kwargs:
        from sb3_silri.silri import SILRI_PRESETS

        kwargs.update(SILRI_PRESETS[kwargs.pop("preset")])
    policy_kwargs = {**kwargs.pop("policy_kwargs", {}), "net_arch": [64, 64]}
    if optimizer_kwargs is not None:
        policy_kwargs["optimizer_kwargs"] = optimizer_kwargs
    algorithm = getattr(sb3_silri, class_name, None) or getattr(sb3_silri.silri, class_name)
    model = algorithm(
        "MultiInputPolicy",
        _make_env(),
        batch_size=32,
        intervention_batch_size=32,
        learning_starts=200,
        policy_kwargs=policy_kwargs,
        seed=0,
        device="cpu",
        **kwargs,
    )
    if hasattr(model, "behavior_pretrain_steps"):
        model.behavior_pretrain_steps = 20
        model.actor_pretrain_steps = min(model.actor_pretrain_steps, 20)
    model.add_demonstrations(record_episodes(_make_env(), FetchReachExpert(gain=0.3), 4, seed=0))
    model.learning_starts = 200
    model.learn(200)
    model.set_logger(configure(None, []))
    steps = []
    for _ in range(STEPS):
        model.train(1, 32)
        logged = model.logger.name_to_value
        steps.append({key: float(value) for key, value in logged.items() if key.startswith(("train/", "offline/"))})
        model.logger.dump()
    weights = {
        name: [float(tensor.double().sum()), float((tensor.double() ** 2).sum())]
        for name, tensor in model.policy.state_dict().items()
        if tensor.is_floating_point()
    }
    return {"steps": steps, "weights": weights}


def main() -> None:
    write_traces(pathlib.Path(__file__).with_name("learner_traces.json"), {setting: trace(setting) for setting in SETTINGS})


if __name__ == "__main__":
    main()
