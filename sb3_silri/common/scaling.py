"""What lets more learner steps per env step help instead of hurt: a critic ensemble whose TD target is the minimum over
a random subset of its critics, and resets of the actor and critics that are trained back on D_R ∪ D_I before the
robot runs them.

- The target subset is REDQ's (Chen et al., 2021) and RLPD's (Ball et al., 2023): with N critics
  (``policy_kwargs=dict(n_critics=N)``), each critic update takes its target's minimum over M of them drawn afresh,
  which keeps the overestimation a high update ratio feeds on in check while the ensemble's mean stays unbiased.
- Resets are D'Oro et al.'s (2023) remedy for the plasticity a high replay ratio wears out: every ``reset_interval``
  learner steps the actor and the critics (and their targets and optimizers) start from fresh weights. With a person
  at the controls a fresh policy must never reach the robot: the reset networks are trained for ``reset_catch_up``
  learner steps on D_R ∪ D_I inside the same ``train`` call, before any env step (synchronous) or publication (the
  actor–learner split) can see them. λ(s), β and a frozen (pretrained) encoder are kept.
- Weight decay is AdamW's (Loshchilov & Hutter, 2019), decoupled from the gradient: before each optimizer step of the
  actor or the critics their weights shrink by ``lr * weight_decay``. It bounds the growth of the weights' norm that
  comes with many learner steps per env step; as it acts once per learner step, it bites harder the more there are.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th

#: The settings of ``scaling_kwargs`` and their defaults (everything off: the algorithms as published).
SCALING_DEFAULTS: dict[str, Any] = {
    "target_critics": None,
    "reset_interval": None,
    "reset_catch_up": 0,
    "weight_decay": 0.0,
    "seed": None,
}


class Scaling:
    """
    An algorithm's ``scaling_kwargs``: the target subset, the reset schedule and the weight decay.

    :param n_critics: The critics the policy has
    :param target_critics: M: each update's target takes the minimum over M critics drawn at random (None: over all)
    :param reset_interval: Learner steps between resets of the actor and critics (None: never), catch-up not counted
    :param reset_catch_up: Learner steps the reset networks train on D_R ∪ D_I before the robot can run them
    :param weight_decay: Decoupled weight decay of the actor's and the critics' optimizer steps (0: none)
    :param seed: Seed of the subsets' generator (None: the model's seed)
    :raises ValueError: Naming the setting that is out of range and the fix
    """

    def __init__(
        self,
        n_critics: int,
        target_critics: int | None = None,
        reset_interval: int | None = None,
        reset_catch_up: int = 0,
        weight_decay: float = 0.0,
        seed: int | None = None,
    ):
        if target_critics is not None and not 1 <= target_critics <= n_critics:
            raise ValueError(
                f"scaling_kwargs target_critics must be between 1 and the policy's n_critics ({n_critics}), got "
                f"{target_critics}: give the ensemble more critics with policy_kwargs=dict(n_critics=...)"
            )
        if reset_interval is not None and reset_interval < 1:
            raise ValueError(f"scaling_kwargs reset_interval must be >= 1 learner step or None, got {reset_interval}")
        if reset_catch_up < 0:
            raise ValueError(f"scaling_kwargs reset_catch_up must be >= 0 learner steps, got {reset_catch_up}")
        if not weight_decay >= 0.0:
            raise ValueError(f"scaling_kwargs weight_decay must be >= 0 (0 switches it off), got {weight_decay}")
        self.n_critics = n_critics
        self.target_critics = target_critics
        self.reset_interval = reset_interval
        self.reset_catch_up = reset_catch_up
        self.weight_decay = float(weight_decay)
        self.rng = np.random.default_rng(seed)
        #: The critics the last target was taken over (for inspection and tests).
        self.last_subset: tuple[int, ...] = tuple(range(n_critics))

    @classmethod
    def from_kwargs(cls, scaling_kwargs: dict[str, Any] | None, n_critics: int, seed: int | None) -> "Scaling":
        """:raises ValueError: If ``scaling_kwargs`` holds a key that is not a setting"""
        kwargs = dict(scaling_kwargs or {})
        unknown = sorted(set(kwargs) - set(SCALING_DEFAULTS))
        if unknown:
            raise ValueError(f"scaling_kwargs {unknown} are not settings; it takes {sorted(SCALING_DEFAULTS)}")
        kwargs.setdefault("seed", seed)
        return cls(n_critics, **kwargs)

    def target_subset(self, next_q_values: Sequence[th.Tensor]) -> tuple[th.Tensor, ...]:
        """:return: The target critics' values the TD target's minimum is taken over (a fresh random subset)"""
        if self.target_critics is None or self.target_critics == len(next_q_values):
            return tuple(next_q_values)
        chosen = self.rng.choice(len(next_q_values), size=self.target_critics, replace=False)
        self.last_subset = tuple(int(index) for index in np.sort(chosen))
        return tuple(next_q_values[index] for index in self.last_subset)

    def reset_due(self, learner_steps: int) -> bool:
        """:param learner_steps: Learner steps so far, catch-up steps not counted :return: Whether to reset now"""
        return self.reset_interval is not None and learner_steps > 0 and learner_steps % self.reset_interval == 0


def decay_weights(optimizer: th.optim.Optimizer, weight_decay: float) -> None:
    """
    AdamW's decoupled decay: every parameter of ``optimizer`` shrinks by its group's ``lr * weight_decay`` (to run
    right before ``optimizer.step()``, so that the learning-rate schedule SB3 writes into the groups is the one used).

    :param optimizer: The optimizer of the network to decay
    :param weight_decay: The decay per unit of learning rate
    """
    with th.no_grad():
        for group in optimizer.param_groups:
            shrink = 1.0 - group["lr"] * weight_decay
            for parameter in group["params"]:
                parameter.mul_(shrink)


def reinitialise(module: th.nn.Module) -> None:
    """Fresh weights for every trainable layer of ``module`` (its own initialisation); frozen ones (a pretrained
    encoder) are kept."""
    for layer in module.modules():
        reset = getattr(layer, "reset_parameters", None)
        parameters = list(layer.parameters(recurse=False))
        if reset is not None and parameters and all(parameter.requires_grad for parameter in parameters):
            reset()


def reset_networks(networks: Sequence[tuple[th.nn.Module, th.nn.Module | None]]) -> None:
    """
    Reinitialise each online network, copy it into its target, and clear its optimizer's moments.

    :param networks: (online network with an ``optimizer``, its target or None) pairs
    """
    for online, target in networks:
        reinitialise(online)
        if target is not None:
            target.load_state_dict(online.state_dict())
        optimizer = online.optimizer
        optimizer.state.clear()
