"""
The two pluggable pieces of SiLRI: the constraint of Eq. (3), ``d(π(s), μβ(s)) ≤ tolerance(s)``, and how its
state-wise multiplier λ(s) is updated (Eq. 11). Each is chosen by name, both take their settings from one
``constraint_kwargs`` dict (:func:`make_constraint`):

- constraints (:data:`CONSTRAINTS`): ``"squared"`` (‖π − μβ‖² against κ·σ̄β + c, as the paper prints it), ``"norm"``
  (‖π − μβ‖ against κ·σ̄β + c, as the authors' released code computes it), and issue 15's ``"standardized"``
  (Σ((π − μβ)/σβ)² against χ²_k(q)) and ``"spread"`` (‖π − μβ‖² against β's own q-spread);
- λ updates (:data:`LAGRANGE_UPDATES`): ``"gradient"`` (Eq. 11 minimised by λ's optimizer), ``"dual_ascent"``
  (issue 15: λ's network regressed onto its projected dual-ascent iterate) and ``"constant"`` (λ(s) fixed: the
  paper's "constant λ" ablation, and with 0 its "w/o BC").

Why each variant exists, and what it measured: ``docs/experiments/constraint_variants.md``.
"""

import inspect
from typing import Any

import torch as th
import torch.nn.functional as F

from sb3_silri.common.losses import squared_action_distance
from sb3_silri.silri.losses import lagrange_loss

CONSTRAINTS = ("squared", "norm", "standardized", "spread")
LAGRANGE_UPDATES = ("gradient", "dual_ascent", "constant")


def constraint_distance(
    actions: th.Tensor, behavior_mean: th.Tensor, kind: str = "squared", behavior_std: th.Tensor | None = None
) -> th.Tensor:
    """
    The distance of Eq. (3)'s constraint: ``‖π(s) − μβ(s)‖²`` (``"squared"``, also ``"spread"``), ``‖π(s) − μβ(s)‖``
    (``"norm"``) or ``Σ_i ((π_i(s) − μβ_i(s)) / σβ_i(s))²`` (``"standardized"``).

    :param actions: π(s) over the continuous action dimensions, shape (batch, n)
    :param behavior_mean: μβ(s), shape (batch, n)
    :param kind: One of :data:`CONSTRAINTS`
    :param behavior_std: σβ(s), shape (batch, n); needed by ``"standardized"`` only
    :return: The distance per state, shape (batch, 1)
    """
    if kind == "standardized":
        if behavior_std is None:
            raise ValueError("the standardized constraint distance needs β's standard deviation (behavior_std)")
        return (((actions - behavior_mean) / behavior_std) ** 2).sum(dim=1, keepdim=True)
    squared = squared_action_distance(actions, behavior_mean)
    if kind in ("squared", "spread"):
        return squared
    if kind == "norm":
        # sqrt's gradient is infinite at 0; where π = μβ exactly, the subgradient 0 is the norm's own.
        return th.where(squared > 0, squared.clamp_min(1e-12).sqrt(), th.zeros_like(squared))
    raise ValueError(f"constraint distance must be one of {CONSTRAINTS}, got {kind!r}")


def chi2_quantiles(dof: th.Tensor, quantile: float, iterations: int = 200) -> th.Tensor:
    """
    :param dof: Degrees of freedom, any (also non-integer) positive values, float64
    :param quantile: q in (0, 1)
    :param iterations: Bisection steps on [0, 10·dof + 100] (60 already reach float64's resolution there)
    :return: The q-quantile of the χ² distribution for each entry (bisection on its CDF, the regularised lower
        incomplete gamma function P(k/2, x/2))
    """
    low, high = th.zeros_like(dof), 10.0 * dof + 100.0
    for _ in range(iterations):
        middle = (low + high) / 2.0
        below = th.special.gammainc(dof / 2.0, middle / 2.0) < quantile
        low, high = th.where(below, middle, low), th.where(below, high, middle)
    return (low + high) / 2.0


def chi2_quantile(dof: int, quantile: float) -> float:
    """
    :param dof: Degrees of freedom k (the continuous action dimensions)
    :param quantile: q in (0, 1)
    :return: The q-quantile of the χ² distribution with k degrees of freedom (exact to 1e-10)
    """
    return float(chi2_quantiles(th.tensor(float(dof), dtype=th.float64), quantile))


def spread_quantile(behavior_std: th.Tensor, quantile: float) -> th.Tensor:
    """
    The q-quantile of ``‖a − μβ(s)‖²`` for ``a ~ β(·|s)``, per state: a weighted sum of χ²₁ variables, approximated by
    the scaled χ² with its mean and variance (Welch–Satterthwaite: g·χ²_h, g = Σσ⁴/Σσ², h = (Σσ²)²/Σσ⁴), exact where
    all σ are equal. No gradient flows through it: Eq. (10) and (11) hold the tolerance fixed.

    :param behavior_std: σβ(s), shape (batch, n)
    :param quantile: q in (0, 1)
    :return: The bound per state, shape (batch, 1)
    """
    variance = behavior_std.detach().double() ** 2
    first = variance.sum(dim=1, keepdim=True)
    second = (variance**2).sum(dim=1, keepdim=True).clamp_min(1e-300)
    dof = first**2 / second
    # 60 bisection steps for every state at once: this runs at every learner step.
    return (second / first.clamp_min(1e-300) * chi2_quantiles(dof, quantile, iterations=60)).to(behavior_std.dtype)


def softplus_inverse(value: th.Tensor) -> th.Tensor:
    """:return: z with softplus(z) = value, for value > 0 (log(expm1(v)), written to stay finite for large v)"""
    return value + th.log(-th.expm1(-value))


def dual_ascent_lagrange_loss(
    lagrange_logit: th.Tensor,
    slack: th.Tensor,
    tolerance: th.Tensor | float,
    step_size: float,
    floor: float,
    ceiling: float,
    step_bound: float | None = None,
) -> th.Tensor:
    """
    Eq. (11)'s multiplier by projected dual ascent per state: the next iterate
    ``λ⁺(s) = clip(λ(s) + η·r(s), floor, ceiling)`` with the relative slack ``r(s) = slack(s)/tolerance(s)`` (clipped
    to [−b, b] with a ``step_bound`` b) is the regression target of λ's network in the softplus' pre-activation:
    ``mean_s (z(s) − softplus⁻¹(λ⁺(s)))²``, λ(s) = softplus(z(s)).

    :param lagrange_logit: z(s), λ's pre-activation, with gradient, shape (batch, 1)
    :param slack: Constraint distance minus tolerance per state, shape (batch, 1)
    :param tolerance: The constraint's tolerance, shape (batch, 1) or a number
    :param step_size: η, the change of λ per update at a relative slack of 1
    :param floor: Least λ (> 0)
    :param ceiling: Largest λ
    :param step_bound: The largest ``|r(s)|`` a state's step uses; None leaves r(s) unbounded
    :return: The scalar loss
    """
    with th.no_grad():
        lagrange = F.softplus(lagrange_logit)
        relative_slack = slack / tolerance
        if step_bound is not None:
            relative_slack = relative_slack.clamp(-step_bound, step_bound)
        target = (lagrange + step_size * relative_slack).clamp(floor, ceiling)
    return F.mse_loss(lagrange_logit, softplus_inverse(target))


def proportional_lagrange(lagrange: th.Tensor, relative_slack: th.Tensor, gain: float) -> th.Tensor:
    """
    The multiplier Eq. (10) weighs the imitation term with under a proportional term: ``max(0, λ(s) + K_p·r(s))``, r(s)
    the relative slack of the actor's current action (a PID Lagrangian's proportional term, per state).

    :param lagrange: λ(s), shape (batch, 1)
    :param relative_slack: r(s) of the actor's current action, without gradient, shape (batch, 1)
    :param gain: K_p (> 0)
    :return: The actor's multiplier, shape (batch, 1)
    """
    return (lagrange + gain * relative_slack).clamp_min(0.0)


class Constraint:
    """
    Eq. (3)'s constraint ``d(π(s), μβ(s)) ≤ tolerance(s)``: a distance and the tolerance it is held to.

    :param kind: The distance, one of :data:`CONSTRAINTS`
    """

    def __init__(self, kind: str):
        if kind not in CONSTRAINTS:
            raise ValueError(f"constraint must be one of {CONSTRAINTS}, got {kind!r}")
        self.kind = kind

    def distance(self, actions: th.Tensor, behavior_mean: th.Tensor, behavior_std: th.Tensor | None) -> th.Tensor:
        """:return: d(π(s), μβ(s)) per state, shape (batch, 1) (:func:`constraint_distance`; σβ for the standardized)"""
        return constraint_distance(actions, behavior_mean, self.kind, behavior_std)

    def tolerance(self, behavior_std: th.Tensor) -> th.Tensor | float:
        """:return: What the distance may reach at these states, shape (batch, 1) or a number"""
        raise NotImplementedError

    def slack(self, distance: th.Tensor, behavior_std: th.Tensor, tolerance: th.Tensor | float) -> th.Tensor:
        """
        :param distance: :meth:`distance` per state
        :param behavior_std: σβ(s)
        :param tolerance: :meth:`tolerance` at these states (computed once per learner step)
        :return: ``distance − tolerance`` per state: > 0 where the constraint is violated
        """
        return distance - tolerance


class PaperConstraint(Constraint):
    """
    The paper's tolerance, Eq. (3) and (11): ``d ≤ κ·σ̄β(s) + c``, σ̄β the mean of β's standard deviation over the
    continuous action dimensions.

    :param kind: ``"squared"`` (‖π − μβ‖², as printed) or ``"norm"`` (‖π − μβ‖, as released)
    :param n_continuous_actions: The continuous action dimensions (κ under ``kappa="auto"``)
    :param kappa: κ, the tightness of the constraint; "auto" uses the number of continuous action dimensions
    :param relaxation: c, the constant relaxing the constraint (paper 0.1, released code 0.2)
    """

    def __init__(self, kind: str, n_continuous_actions: int, kappa: float | str = "auto", relaxation: float = 0.2):
        if kind not in ("squared", "norm"):
            raise ValueError(f"the paper's constraint measures 'squared' or 'norm' distances, got {kind!r}")
        if kappa != "auto" and not (isinstance(kappa, int | float) and kappa >= 0):
            raise ValueError(f"kappa must be 'auto' or a non-negative number, got {kappa!r}")
        super().__init__(kind)
        self.kappa = float(n_continuous_actions if kappa == "auto" else kappa)
        self.relaxation = relaxation

    def tolerance(self, behavior_std: th.Tensor) -> th.Tensor:
        return self.kappa * behavior_std.mean(dim=1, keepdim=True) + self.relaxation


class QuantileConstraint(Constraint):
    """
    A constraint that holds where π(s) lies inside β's q-region: issue 15's standardized and spread constraints (κ and c
    have no part in them).

    :param kind: ``"standardized"`` or ``"spread"``
    :param quantile: q in (0, 1)
    """

    def __init__(self, kind: str, quantile: float = 0.9):
        if not 0.0 < quantile < 1.0:
            raise ValueError(f"quantile must be a probability strictly between 0 and 1, got {quantile}")
        super().__init__(kind)
        self.quantile = quantile


class StandardizedConstraint(QuantileConstraint):
    """
    Issue 15's scale-free constraint: ``Σ_i ((π_i − μβ_i)/σβ_i)² ≤ χ²_k(q)``.

    :param n_continuous_actions: k, the continuous action dimensions
    :param quantile: q in (0, 1)
    """

    def __init__(self, n_continuous_actions: int, quantile: float = 0.9):
        super().__init__("standardized", quantile)
        self.bound = chi2_quantile(n_continuous_actions, quantile)

    def tolerance(self, behavior_std: th.Tensor) -> float:
        return self.bound


class SpreadConstraint(QuantileConstraint):
    """
    Issue 15's third constraint: ``‖π − μβ‖² ≤`` the q-quantile of ``‖a − μβ(s)‖²`` under β (:func:`spread_quantile`).

    :param n_continuous_actions: The continuous action dimensions (unused: the bound is per state)
    :param quantile: q in (0, 1)
    """

    def __init__(self, n_continuous_actions: int, quantile: float = 0.9):
        super().__init__("spread", quantile)

    def tolerance(self, behavior_std: th.Tensor) -> th.Tensor:
        return spread_quantile(behavior_std, self.quantile)


class LagrangeUpdate:
    """
    How λ(s) learns, and the multiplier the actor's Eq. (10) uses.

    :param proportional_gain: K_p of :func:`proportional_lagrange`: when set, the actor weighs its imitation term with
        ``max(0, λ(s) + K_p·r(s))`` of its current action instead of λ(s); None uses λ(s) (the paper's)
    """

    #: Whether the update trains λ's network at all.
    trains = True

    def __init__(self, proportional_gain: float | None = None):
        if proportional_gain is not None and proportional_gain <= 0:
            raise ValueError(f"proportional_gain must be > 0 or None (the actor then uses λ(s)), got {proportional_gain}")
        self.proportional_gain = proportional_gain

    def multiplier(self, network: th.nn.Module, obs: Any, like: th.Tensor) -> tuple[th.Tensor | None, th.Tensor]:
        """
        :param network: λ's network
        :param obs: Observations
        :param like: A (batch, ·) tensor of the batch's dtype and device
        :return: z(s), the pre-activation of λ(s) = softplus(z(s)), with its graph (for :meth:`loss`; None where the
            update does not train λ), and λ(s) without gradient
        """
        logit = network.logit(obs)
        return logit, F.softplus(logit.detach())

    def actor_multiplier(
        self,
        constraint: Constraint,
        actions: th.Tensor,
        lagrange: th.Tensor,
        behavior_mean: th.Tensor,
        behavior_std: th.Tensor,
        tolerance: th.Tensor | float,
    ) -> th.Tensor:
        """
        :param constraint: The constraint λ belongs to
        :param actions: π(s) over the continuous action dimensions
        :param lagrange: λ(s)
        :param behavior_mean: μβ(s)
        :param behavior_std: σβ(s)
        :param tolerance: The constraint's tolerance at these states
        :return: The multiplier Eq. (10) weighs the imitation term with: λ(s), or with a ``proportional_gain``
            :func:`proportional_lagrange` at ``actions``; without gradient
        """
        if self.proportional_gain is None:
            return lagrange
        with th.no_grad():
            distance = constraint.distance(actions.detach(), behavior_mean, behavior_std)
            relative_slack = constraint.slack(distance, behavior_std, tolerance) / tolerance
            return proportional_lagrange(lagrange, relative_slack, self.proportional_gain)

    def loss(self, logit: th.Tensor, slack: th.Tensor, tolerance: th.Tensor | float) -> th.Tensor:
        """
        :param logit: z(s) of λ(s) = softplus(z(s)) over the learner batch, with its graph
        :param slack: The constraint's slack there, without gradient
        :param tolerance: The constraint's tolerance there
        :return: λ's loss
        """
        raise NotImplementedError


class GradientLagrangeUpdate(LagrangeUpdate):
    """Eq. (11) minimised by λ's own optimizer (the paper's and the released code's)."""

    def loss(self, logit: th.Tensor, slack: th.Tensor, tolerance: th.Tensor | float) -> th.Tensor:
        return lagrange_loss(F.softplus(logit), slack)


class DualAscentLagrangeUpdate(LagrangeUpdate):
    """
    Issue 15: λ's network regressed onto its per-state projected dual-ascent iterate (:func:`dual_ascent_lagrange_loss`);
    give λ a learning rate that lets it follow, e.g. the actor's.

    :param step_size: η: how much λ(s) rises per update where the constraint is violated by its whole tolerance
    :param floor: Least λ(s) (> 0: λ = softplus(z) reaches 0 only as z → −∞)
    :param ceiling: Largest λ(s)
    :param step_bound: The largest ``|slack / tolerance|`` one state's step uses; None leaves it unbounded
    :param proportional_gain: As :class:`LagrangeUpdate`'s
    """

    def __init__(
        self,
        step_size: float = 0.01,
        floor: float = 1e-3,
        ceiling: float = 10.0,
        step_bound: float | None = None,
        proportional_gain: float | None = None,
    ):
        super().__init__(proportional_gain)
        if not 0.0 < floor < ceiling:
            raise ValueError(f"need 0 < floor < ceiling, got {floor} and {ceiling}")
        if step_size <= 0:
            raise ValueError(f"step_size must be > 0, got {step_size}")
        if step_bound is not None and step_bound <= 0:
            raise ValueError(f"step_bound must be > 0 or None (unbounded), got {step_bound}")
        self.step_size, self.floor, self.ceiling, self.step_bound = step_size, floor, ceiling, step_bound

    def loss(self, logit: th.Tensor, slack: th.Tensor, tolerance: th.Tensor | float) -> th.Tensor:
        return dual_ascent_lagrange_loss(logit, slack, tolerance, self.step_size, self.floor, self.ceiling, self.step_bound)


class ConstantLagrange(LagrangeUpdate):
    """
    λ(s) held at a constant and never trained: the paper's "constant λ" ablation, and with 0 its "w/o BC" (Eq. 10 is
    then TD3's −Q).

    :param value: The constant λ (≥ 0)
    """

    trains = False

    def __init__(self, value: float = 0.5):
        if value < 0:
            raise ValueError(f"the constant λ must be >= 0 (it is a Lagrange multiplier), got {value}")
        super().__init__(None)
        self.value = float(value)

    def multiplier(self, network: th.nn.Module, obs: Any, like: th.Tensor) -> tuple[th.Tensor | None, th.Tensor]:
        return None, th.full_like(like[:, :1], self.value)


_CONSTRAINT_CLASSES = {
    "squared": PaperConstraint,
    "norm": PaperConstraint,
    "standardized": StandardizedConstraint,
    "spread": SpreadConstraint,
}
_UPDATE_CLASSES = {
    "gradient": GradientLagrangeUpdate,
    "dual_ascent": DualAscentLagrangeUpdate,
    "constant": ConstantLagrange,
}


def _accepted(cls: type) -> set[str]:
    return {
        name for name in inspect.signature(cls.__init__).parameters if name not in ("self", "kind", "n_continuous_actions")
    }


def make_constraint(
    constraint: str, lagrange_update: str, n_continuous_actions: int, constraint_kwargs: dict[str, Any] | None = None
) -> tuple[Constraint, LagrangeUpdate]:
    """
    :param constraint: One of :data:`CONSTRAINTS`
    :param lagrange_update: One of :data:`LAGRANGE_UPDATES`
    :param n_continuous_actions: The continuous action dimensions
    :param constraint_kwargs: The settings of both (``kappa``, ``relaxation``, ``quantile``; ``step_size``, ``floor``,
        ``ceiling``, ``step_bound``, ``proportional_gain``, ``value``), each given to the piece that takes it
    :return: The constraint and the λ update
    :raises ValueError: For an unknown name, or a setting that neither piece takes
    """
    if constraint not in _CONSTRAINT_CLASSES:
        raise ValueError(f"constraint must be one of {CONSTRAINTS}, got {constraint!r}")
    if lagrange_update not in _UPDATE_CLASSES:
        raise ValueError(f"lagrange_update must be one of {LAGRANGE_UPDATES}, got {lagrange_update!r}")
    constraint_class, update_class = _CONSTRAINT_CLASSES[constraint], _UPDATE_CLASSES[lagrange_update]
    kwargs = dict(constraint_kwargs or {})
    constraint_keys, update_keys = _accepted(constraint_class), _accepted(update_class)
    unknown = sorted(set(kwargs) - constraint_keys - update_keys)
    if unknown:
        raise ValueError(
            f"constraint_kwargs {unknown} are not settings of constraint={constraint!r} (it takes {sorted(constraint_keys)}) "
            f"or lagrange_update={lagrange_update!r} (it takes {sorted(update_keys)})"
        )
    constraint_settings = {key: value for key, value in kwargs.items() if key in constraint_keys}
    if constraint_class is PaperConstraint:
        built: Constraint = PaperConstraint(constraint, n_continuous_actions, **constraint_settings)
    else:
        built = constraint_class(n_continuous_actions, **constraint_settings)
    update = update_class(**{key: value for key, value in kwargs.items() if key in update_keys})
    return built, update
