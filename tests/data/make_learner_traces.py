"""Fixed-seed learner traces of every algorithm: the losses and statistics of 30 learner steps, and the weights after.

``learner_traces.json`` beside this file was written by the reference learner path, the package at commit 57b5380
(before the fast path of issue 27), with this script run against that tree:

    git worktree add /tmp/reference 57b5380
    PYTHONPATH=/tmp/reference:/tmp/reference/envs python tests/data/make_learner_traces.py

``test_fast_path.py`` runs :func:`trace` on the current package and compares.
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
    traces = {setting: trace(setting) for setting in SETTINGS}
    path = pathlib.Path(__file__).with_name("learner_traces.json")
    path.write_text(json.dumps(traces, indent=1, sort_keys=True))
    print(f"wrote {path} ({len(traces)} settings, {STEPS} learner steps each)")


if __name__ == "__main__":
    main()
