"""The fast learner path (issue 27) learns what the reference path learned: losses and weights of fixed-seed runs
against the traces the package wrote before it (``data/learner_traces.json``), and each of its pieces on its own."""

import pathlib

import make_learner_traces
import pytest
import torch as th
from stable_baselines3.common.utils import polyak_update as sb3_polyak_update

from sb3_silri.common.updates import frozen, fused_adam_kwargs, masked_mean, polyak_update, statistic_means

DATA = pathlib.Path(__file__).resolve().parents[2] / "data"

REFERENCE, SAME_MACHINE = make_learner_traces.read_traces(DATA / "learner_traces.json")
OTHER_MACHINE = (
    "the reference traces were written on another CPU or torch (bit-identity holds on one machine only): record them "
    "here as tests/data/make_learner_traces.py says; the within-tolerance test still runs"
)


def _largest_relative_differences(reference: dict, new: dict) -> tuple[float, float]:
    losses = 0.0
    assert len(reference["steps"]) == len(new["steps"]) == make_learner_traces.STEPS
    for old_step, new_step in zip(reference["steps"], new["steps"], strict=True):
        assert set(old_step) == set(new_step)  # the same statistics, logged at the same steps
        for key, value in old_step.items():
            losses = max(losses, abs(new_step[key] - value) / max(abs(value), 1e-8))
    assert set(reference["weights"]) == set(new["weights"])
    weights = max(
        abs(new["weights"][name][moment] - values[moment]) / max(abs(values[moment]), 1e-6)
        for name, values in reference["weights"].items()
        for moment in (0, 1)
    )
    return losses, weights


@pytest.mark.skipif(not SAME_MACHINE, reason=OTHER_MACHINE)
@pytest.mark.parametrize("setting", sorted(make_learner_traces.SETTINGS))
def test_fast_path_is_the_reference_path_but_for_the_fused_optimizer(setting: str) -> None:
    # Adam's reference kernel: every other change (one host read per train call, foreach target updates, no critic
    # weight gradients in the actor's loss, one λ forward per learner step) leaves the arithmetic exactly as it was.
    losses, weights = _largest_relative_differences(REFERENCE[setting], make_learner_traces.trace(setting, {"fused": False}))
    assert losses == 0.0 and weights == 0.0


@pytest.mark.parametrize("setting", sorted(make_learner_traces.SETTINGS))
def test_fast_path_learns_the_same_within_float_tolerance(setting: str) -> None:
    # The fused Adam kernel rounds differently (measured: at most 4e-7 relative in any loss, 6e-6 in a weight's sum,
    # after 30 learner steps), as another CPU's kernels do (2e-6 and 5e-6); a wrong update would differ by orders of
    # magnitude more.
    losses, weights = _largest_relative_differences(REFERENCE[setting], make_learner_traces.trace(setting))
    assert losses < 1e-5 and weights < 1e-4


def test_polyak_update_is_bit_identical_to_sb3() -> None:
    th.manual_seed(0)
    online = [th.randn(64, 32), th.randn(32)]
    ours = [th.randn(64, 32), th.randn(32)]
    theirs = [tensor.clone() for tensor in ours]
    for _ in range(5):
        polyak_update(online, ours, 0.005)
        sb3_polyak_update(online, theirs, 0.005)
    assert all(th.equal(a, b) for a, b in zip(ours, theirs, strict=True))
    with pytest.raises(ValueError, match="2 parameters for 1 targets"):
        polyak_update(online, ours[:1], 0.1)


def test_frozen_critic_gives_the_actor_its_gradient_and_the_critic_none() -> None:
    th.manual_seed(0)
    actor, critic = th.nn.Linear(3, 2), th.nn.Sequential(th.nn.Linear(2, 4), th.nn.Tanh(), th.nn.Linear(4, 1))
    obs = th.randn(8, 3)
    critic(actor(obs)).mean().backward()
    expected = [p.grad.clone() for p in actor.parameters()]
    actor.zero_grad()
    critic.zero_grad(set_to_none=True)
    with frozen(critic, keep=actor):
        loss = critic(actor(obs)).mean()
    loss.backward()
    assert all(th.equal(p.grad, g) for p, g in zip(actor.parameters(), expected, strict=True))
    assert all(p.grad is None for p in critic.parameters())
    assert all(p.requires_grad for p in critic.parameters())  # restored after the block


def test_frozen_keeps_the_gradient_of_parameters_shared_with_the_actor() -> None:
    shared = th.nn.Linear(3, 3)
    critic = th.nn.Sequential(shared, th.nn.Linear(3, 1))
    with frozen(critic, keep=shared):
        assert shared.weight.requires_grad and not critic[1].weight.requires_grad


def test_masked_mean_and_statistic_means_leave_out_undefined_updates() -> None:
    values = th.tensor([[1.0], [2.0], [4.0]])
    assert masked_mean(values, th.tensor([[True], [False], [True]])).item() == 2.5
    assert th.isnan(masked_mean(values, th.zeros(3, 1, dtype=th.bool)))
    stats = {
        "loss": [th.tensor(1.0), th.tensor(3.0)],
        "where_violated": [th.tensor(float("nan")), th.tensor(5.0)],
        "never": [th.tensor(float("nan"))],
        "number": [0.25, 0.75],
        "empty": [],
    }
    assert statistic_means(stats) == {"loss": 2.0, "where_violated": 5.0, "number": 0.5}


def test_fused_adam_unless_the_user_chose() -> None:
    assert fused_adam_kwargs(th.optim.Adam, None) == {"fused": True}
    assert fused_adam_kwargs(th.optim.Adam, {"foreach": False}) == {"foreach": False}
    assert fused_adam_kwargs(th.optim.Adam, {"fused": False, "eps": 1e-5}) == {"fused": False, "eps": 1e-5}
    assert fused_adam_kwargs(th.optim.SGD, {"momentum": 0.9}) == {"momentum": 0.9}
