"""SiLRI: State-wise Lagrangian Reinforcement learning from suboptimal Interventions, on SB3's TD3."""

from collections import defaultdict
from typing import Any, ClassVar

import torch as th
import torch.nn.functional as F
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_silri.common.intervention_td3 import (  # noqa: F401  (TARGET_UPDATES, gripper_bc_loss, td_loss re-exported)
    TARGET_UPDATES,
    InterventionTD3,
    gripper_bc_loss,
    td_loss,
)
from sb3_silri.common.interventions import InterventionMixin, counts_learner_time
from sb3_silri.common.updates import Statistic, frozen, masked_mean, statistic_means
from sb3_silri.silri.policies import (
    BehaviorNetwork,
    CnnPolicy,
    GripperNetwork,
    LagrangeNetwork,
    MlpPolicy,
    MultiInputPolicy,
    SiLRIPolicy,
)

#: The distance between π(s) and μβ(s) in the constraint: "squared" ‖π − μβ‖², as the paper prints Eq. (3), (10) and
#: (11), or "norm" ‖π − μβ‖, as the authors' released code computes it in the actor and the λ loss; two variants of
#: issue 15 also change the tolerance: "standardized" Σ((π − μβ)/σβ)² against χ²_k(q), and "spread" ‖π − μβ‖² against
#: the q-quantile of ‖a − μβ(s)‖² for a ~ β(·|s) (:func:`spread_quantile`).
CONSTRAINT_DISTANCES = ("squared", "norm", "standardized", "spread")
#: How λ(s) is trained: "gradient" (Eq. 11 minimised by λ's optimizer, the paper's and the released code's) or
#: "dual_ascent" (issue 15: per-state projected dual ascent, λ's network regressed onto its own next iterate,
#: :func:`dual_ascent_lagrange_loss`).
LAGRANGE_UPDATES = ("gradient", "dual_ascent")


def squared_action_distance(actions: th.Tensor, targets: th.Tensor) -> th.Tensor:
    """
    :param actions: Actions, shape (batch, n)
    :param targets: The actions they are compared with (μβ(s), the human's), shape (batch, n)
    :return: ``‖actions − targets‖²`` per state, shape (batch, 1): Eq. (3)'s distance as printed, and the
        behavior-cloning term of HG-DAgger, ConRFT and the actor's pre-training
    """
    return ((actions - targets) ** 2).sum(dim=1, keepdim=True)


def constraint_distance(
    actions: th.Tensor, behavior_mean: th.Tensor, kind: str = "squared", behavior_std: th.Tensor | None = None
) -> th.Tensor:
    """
    The distance of the constraint of Eq. (3): ``‖π(s) − μβ(s)‖²`` (``kind="squared"``, the paper's),
    ``‖π(s) − μβ(s)‖`` (``kind="norm"``, the authors' released code), or ``Σ_i ((π_i(s) − μβ_i(s)) / σβ_i(s))²``
    (``kind="standardized"``, this package's scale-free variant, issue 15: the distance in β's own units);
    ``kind="spread"`` is the squared distance again (its tolerance differs, :func:`spread_quantile`).

    :param actions: π(s) over the continuous action dimensions, shape (batch, n)
    :param behavior_mean: μβ(s), shape (batch, n)
    :param kind: One of :data:`CONSTRAINT_DISTANCES`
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
    raise ValueError(f"constraint distance must be one of {CONSTRAINT_DISTANCES}, got {kind!r}")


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
    :return: The q-quantile of the χ² distribution with k degrees of freedom (:func:`chi2_quantiles`; exact to 1e-10)
    """
    return float(chi2_quantiles(th.tensor(float(dof), dtype=th.float64), quantile))


def spread_quantile(behavior_std: th.Tensor, quantile: float) -> th.Tensor:
    """
    The tolerance of the "spread" constraint (issue 15, third variant): the q-quantile of ``‖a − μβ(s)‖²`` for
    ``a ~ β(·|s)``, per state, in squared action units.

    ``‖a − μβ‖² = Σ_i σβ_i²·z_i²`` is a weighted sum of χ²₁ variables. Its quantile has no closed form, so it is
    approximated by a scaled χ² with the same mean and variance (Welch–Satterthwaite: g·χ²_h with
    g = Σσ⁴/Σσ², h = (Σσ²)²/Σσ⁴, h between 1 and k), whose quantile is found by bisection on the regularised
    incomplete gamma function for every state at once; it is within 6 % of a Monte-Carlo quantile (k ≤ 7,
    q from 0.5 to 0.99; ``tests/sb3-silri/test_spread_constraint.py``), and exact, σ²·χ²_k(q), where all σ are
    equal. No gradient flows through it: Eq. (10) and (11) hold the tolerance fixed.

    Why this tolerance: the standardized constraint (Σ((π − μβ)/σβ)² ≤ χ²_k(q)) puts β's precision into the distance,
    so the actor's imitation weight is λ·σβ⁻² and λ itself need not differ between states (issue 15's second variant
    measured λ 1.8× higher where violated, while λ·σβ⁻² was 3.5–5.9× higher where the human is consistent). Here the
    distance stays the paper's ‖π − μβ‖², so λ(s) is the imitation weight itself, and the human's consistency is in the
    bound: a consistent human (small σβ) gives a tight constraint in action units, an inconsistent one a loose one.
    A dimension the human never moves (σβ at its floor) adds nothing to the bound and a weight of 1 to the distance,
    where the standardized distance weights it by σβ⁻² ≈ 10¹⁰.

    :param behavior_std: σβ(s), shape (batch, n)
    :param quantile: q in (0, 1)
    :return: The bound per state, shape (batch, 1)
    """
    variance = behavior_std.detach().double() ** 2
    first = variance.sum(dim=1, keepdim=True)
    second = (variance**2).sum(dim=1, keepdim=True).clamp_min(1e-300)
    dof = first**2 / second
    # χ²_h(q) for each state's (non-integer) h, all states at once; 60 steps: this runs at every learner step.
    return (second / first.clamp_min(1e-300) * chi2_quantiles(dof, quantile, iterations=60)).to(behavior_std.dtype)


def standardized_lagrange_loss(lagrange: th.Tensor, standardized_distance: th.Tensor, bound: th.Tensor | float) -> th.Tensor:
    """
    Eq. (11) with the scale-free constraint (issue 15): ``mean_s[−λ(s)·(Σ_i ((π_i − μβ_i)/σβ_i)² − χ²_k(q))]``; with
    the "spread" constraint the same form takes ‖π − μβ‖² and :func:`spread_quantile`'s per-state bound.

    If π(s) were a draw from β(·|s), the standardized distance would be χ²-distributed with k degrees of freedom,
    so the constraint holds exactly where π(s) lies inside β's q-region: a consistent human (small σβ) means a
    tight constraint, an inconsistent one a loose constraint, in every dimension separately, with no κ and no c
    to tune against the action scale. The paper's tolerance κ·σ̄β + c compares a standard deviation with a
    (squared) distance instead, and binds only about one action unit away from μβ.

    :param lagrange: λ(s), shape (batch, 1)
    :param standardized_distance: ``constraint_distance(..., kind="standardized")``, shape (batch, 1)
    :param bound: χ²_k(q), see :func:`chi2_quantile` (or the spread bound, shape (batch, 1))
    :return: The scalar loss
    """
    return (-lagrange * (standardized_distance - bound).detach()).mean()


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
    Eq. (11)'s multiplier by projected dual ascent per state (issue 15): the next iterate
    ``λ⁺(s) = clip(λ(s) + η·r(s), floor, ceiling)`` with the relative slack ``r(s) = slack(s)/tolerance(s)`` is the
    regression target of λ's network, in the softplus' pre-activation: ``mean_s (z(s) − softplus⁻¹(λ⁺(s)))²``,
    λ(s) = softplus(z(s)). With ``step_bound`` b, r(s) is clipped to [−b, b] first.

    Why not Eq. (11)'s gradient: λ's network is trained by Adam, whose step follows the sign of the gradient and not its
    size, so Eq. (11) moves λ(s) at a rate set by the learning rate alone, the same for a violation of 0.1 as of 1 and
    with no bound (``tests/sb3-silri/test_dual_ascent_lagrange.py``). At the paper's rate (3e-6) that is too slow to come back:
    in issue 15's design runs λ fell from 0.5 to 0.01 in the first ~2,000 updates, while the actor's behavior-cloning
    warm start made every state satisfied, and stayed there although a third of the visited states violated the
    constraint at the end (``benchmarks/constraint_by_phase.py``); at a rate fast enough to come back it overshoots.
    Here each state's λ moves by η times its relative slack per update: proportional to the violation, bounded, and
    set by η rather than by the optimizer, which only has to let the network follow (give λ the actor's learning rate).
    The floor keeps z finite, so the way back from it is a bounded number of updates. The slack is divided by the
    tolerance so that η means the same for every constraint distance (a violation by the whole tolerance raises λ by η).

    Why bound the step (issue 15's fourth variant): r(s) is at least −1 (π(s) = μβ(s)) but has no upper limit, and on
    the trained FetchPickAndPlace runs of the unbounded step it is heavy-tailed (largest r 6 to 56 per run, its mean
    above 0 in most phases while the mean of r clipped to [−1, 1] is below 0). The network cannot give every state its
    own λ: violated and satisfied states are interleaved (a state's 5 nearest visited states share its label only
    0.07–0.13 more often than chance), so it fits the local mean of the targets, and a few far violations lift λ over
    their whole neighbourhood, clearly satisfied states included (median λ 0.81 where r < −0.5 in the approach,
    against 0.01 there in the transport; ``benchmarks/constraint_by_phase.py``). Bounded, each state moves λ by at most
    η either way, so λ rises over a region only where its states are violated more than they hold. Measured on the
    FetchPush design runs (``docs/results.md``, fourth variant): λ on clearly satisfied approach states fell on 2 of 3
    seeds and rose on the third, and the declared gate was negative, so the heavy tail is only part of the cause.

    :param lagrange_logit: z(s), λ's pre-activation, with gradient, shape (batch, 1)
    :param slack: Constraint distance minus tolerance per state, shape (batch, 1)
    :param tolerance: χ²_k(q), or κ·σ̄β(s) + c, shape (batch, 1) or a number
    :param step_size: η, the change of λ per update at a relative slack of 1
    :param floor: Least λ (> 0)
    :param ceiling: Largest λ
    :param step_bound: The largest |r(s)| a state's step uses; None leaves r(s) unbounded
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
    The multiplier the actor's Eq. (10) uses with a proportional term (issue 15's fifth variant):
    ``λ_π(s) = max(0, λ(s) + K_p·r(s))``, r(s) = slack(s)/tolerance(s) of the actor's current action, λ(s) the
    network's (the integral of the dual ascent, :func:`dual_ascent_lagrange_loss`).

    Why: issue 15's probe followed the same 318 states through three FetchPush trainings of the third variant
    (``benchmarks/lagrange_probe.py``, ``docs/results.md``). λ(s) moved the way its own state's slack asked in 55–56 %
    of clear cases, and at the end 39–46 % of the violated states had λ < 0.05. The network's λ at a state does not
    follow that state's targets: each target differs from λ by at most η·|r| = 0.01·|r|, and Adam normalises that
    small gradient into a step whose direction the whole minibatch sets. Where the constraint is
    state-wise, something must respond to each state's own slack in the update that sees it. This is the
    proportional term of a PID Lagrangian (Stooke et al., 2020) taken per state. It is also the multiplier of the
    Powell–Hestenes–Rockafellar augmented Lagrangian: its penalty ``(max(0, λ + ρg)² − λ²)/2ρ`` on the constraint
    g = r ≤ 0 has the gradient ``max(0, λ + ρg)·∇g``, here with ρ = K_p, and applied to Eq. (10)'s distance rather than
    to r, which differs from it by the factor 1/tolerance. A state violated by its whole tolerance gets K_p more
    imitation weight at once. A state clearly inside its bound (r < −λ/K_p) gets none, however high λ's network holds
    it, which is complementary slackness state by state. λ's network and its targets are unchanged; only the actor
    sees λ_π.

    :param lagrange: λ(s), shape (batch, 1)
    :param relative_slack: r(s) of the actor's current action, without gradient, shape (batch, 1)
    :param gain: K_p (> 0)
    :return: λ_π(s), shape (batch, 1)
    """
    return (lagrange + gain * relative_slack).clamp_min(0.0)


def actor_loss(
    q_values: th.Tensor,
    actions: th.Tensor,
    behavior_mean: th.Tensor,
    lagrange: th.Tensor,
    rl_term: bool = True,
    distance_kind: str = "squared",
    behavior_std: th.Tensor | None = None,
) -> th.Tensor:
    """
    Actor loss, Eq. (10) (``eqn:actor_loss``):
    ``mean_s[(−Q(s, π(s)) + λ(s)·‖π(s) − μβ(s)‖²) / (λ(s) + 1)]``, λ and β held fixed; with
    ``distance_kind="norm"`` the distance is ``‖π(s) − μβ(s)‖`` (the released code's).

    With λ = 0 it is TD3's ``−Q`` (the "w/o BC" ablation); with ``rl_term=False`` the Q term is dropped and
    the loss is plain behavior cloning towards μβ, ``mean ‖π − μβ‖²`` (the "w/o RL" ablation).

    :param q_values: Q(s, π(s)), the minimum over the twin critics, shape (batch, 1)
    :param actions: π(s) over the continuous action dimensions, shape (batch, n)
    :param behavior_mean: μβ(s), shape (batch, n)
    :param lagrange: λ(s) ≥ 0, shape (batch, 1)
    :param rl_term: Whether the Q term takes part
    :param distance_kind: One of :data:`CONSTRAINT_DISTANCES`
    :param behavior_std: σβ(s), shape (batch, n), for ``distance_kind="standardized"``
    :return: The scalar loss
    """
    lagrange = lagrange.detach()
    std = None if behavior_std is None else behavior_std.detach()
    distance = constraint_distance(actions, behavior_mean.detach(), distance_kind, std)
    if not rl_term:
        return distance.mean()
    return ((-q_values + lagrange * distance) / (lagrange + 1.0)).mean()


def lagrange_loss(
    lagrange: th.Tensor,
    distance: th.Tensor,
    behavior_std_mean: th.Tensor,
    kappa: float,
    relaxation: float,
) -> th.Tensor:
    """
    Loss of the state-wise Lagrange multiplier, Eq. (11) (``eqn:lag_loss``):
    ``mean_s[−λ(s)·(‖π(s) − μβ(s)‖² − κ·σ̄β(s) − c)]``, π and β held fixed. Gradient descent raises λ(s)
    where the constraint is violated and lowers it where it holds.

    :param lagrange: λ(s), shape (batch, 1)
    :param distance: The constraint distance (:func:`constraint_distance`: ‖π(s) − μβ(s)‖² as printed, or
        ‖π(s) − μβ(s)‖ as released), shape (batch, 1)
    :param behavior_std_mean: σ̄β(s), β's standard deviation averaged over the continuous dims, (batch, 1)
    :param kappa: κ, the tightness of the constraint (paper: the number of continuous action dims)
    :param relaxation: c, the constant relaxing the constraint (paper: 0.1)
    :return: The scalar loss
    """
    slack = (distance - kappa * behavior_std_mean - relaxation).detach()
    return (-lagrange * slack).mean()


def behavior_nll_loss(mean: th.Tensor, std: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """
    Behavior-policy loss, Eq. (12) (``eqn:beta_loss``): ``−mean_{(s,a)∈D_I} log β(a|s)`` for the diagonal
    Gaussian β = N(μβ(s), σβ(s)²), summed over the continuous action dimensions.

    :param mean: μβ(s), shape (batch, n)
    :param std: σβ(s), shape (batch, n)
    :param actions: Human actions (normalised to [-1, 1]), shape (batch, n)
    :return: The scalar loss
    """
    return -th.distributions.Normal(mean, std).log_prob(actions).sum(dim=1).mean()


class SiLRI(InterventionTD3):
    """
    SiLRI (Real-world Reinforcement Learning from Suboptimal Interventions): TD3-style actor-critic whose
    actor is held close to a Gaussian model β of the human's interventions wherever the human is consistent
    (small σβ), by a state-wise Lagrange multiplier λ(s), and left free to improve by RL where the human is
    not. Two buffers: D_R (every transition) and D_I (interventions and demonstrations).

    The defaults are the paper's hyperparameters and, where the paper is silent or differs, the authors' released
    code (``SILRI_PRESETS["released"]``), which reached 90 % on FetchReach in half the env steps of the
    printed setting (``SILRI_PRESETS["printed"]``) in the measurement of ``docs/results.md``.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy, or a SiLRIPolicy subclass)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: Learning rate of the actor and critics (a schedule is accepted)
    :param buffer_size: Capacity of the online buffer D_R
    :param learning_starts: How many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size drawn from D_R for each update
    :param tau: Polyak coefficient of the target actor and critics
    :param gamma: Discount factor
    :param train_freq: Update the model every ``train_freq`` steps (int or tuple such as ``(5, "step")``)
    :param gradient_steps: Learner steps per rollout (the update-to-data ratio); -1 means as many as env steps
    :param action_noise: Exploration noise; when None, Gaussian noise of ``exploration_noise_std``
    :param replay_buffer_class: Class of D_R (for instance ``HerReplayBuffer``); D_I is always a plain buffer
    :param replay_buffer_kwargs: Keyword arguments of D_R
    :param optimize_memory_usage: Memory-efficient variant of D_R (never used for D_I)
    :param n_steps: n-step returns for D_R (Box observations only)
    :param target_policy_noise: Std of the Gaussian noise added to the target actor's action in the TD target
    :param target_noise_clip: Clip of that noise; None leaves it unclipped, as the public code does
    :param exploration_noise_std: Std of the Gaussian exploration noise (normalised units) when
        ``action_noise`` is None; the discrete gripper dimension gets none
    :param intervention_buffer_size: Capacity of the intervention buffer D_I
    :param intervention_batch_size: Minibatch size drawn from D_I for each update and each β step
    :param kappa: κ of Eq. (3) and (11); "auto" uses the number of continuous action dimensions
    :param constraint_relaxation: c of Eq. (11)
    :param behavior_pretrain_steps: β steps run once demonstrations have been added
    :param behavior_update_interval: Run a round of β steps each time this many online intervention
        transitions have entered D_I
    :param behavior_gradient_steps: β steps per round
    :param critic_updates_per_step: Critic steps per learner step (the extra ones are critic-only); the paper does
        not say, the released code runs 2 (``utd_ratio``) for SiLRI and HIL-SERL alike
    :param target_update: When the targets are Polyak-averaged, one of :data:`TARGET_UPDATES`: ``"learner_step"``
        (once, after critic, actor and λ: the paper's Algorithm 1) or ``"critic_step"`` (after every critic step,
        target actor included: the released code)
    :param actor_pretrain_steps: Behavior-cloning steps of the actor on D_I (towards the human's actions) run once,
        right after β's pre-training, the target actor then copied from the result; 0 skips it (the paper does not
        mention it, the released code runs 500)
    :param max_grad_norm: Global gradient-norm bound of every optimizer step (critic, actor, β, λ, gripper head);
        None does not clip (the paper does not say, the released code clips at 40)
    :param behavior_batch_size: Minibatch size of D_I for each β (and gripper-head and actor pre-training) step
        (the paper does not say, the released code uses 256)
    :param constraint_distance: The distance in Eq. (10) and (11), one of :data:`CONSTRAINT_DISTANCES`:
        ``"squared"`` ‖π − μβ‖² as the paper prints it, ``"norm"`` ‖π − μβ‖ as the released code computes it, or
        ``"standardized"`` Σ((π − μβ)/σβ)² against the χ² bound of ``constraint_quantile`` instead of κ·σ̄β + c
        (this package's scale-free variant, :func:`standardized_lagrange_loss`; κ and c are then unused), or
        ``"spread"`` ‖π − μβ‖² against the q-quantile of ‖a − μβ‖² under β (:func:`spread_quantile`; κ, c unused)
    :param constraint_quantile: q of the standardized and spread constraints: they hold where π(s) lies inside β's
        q-region
    :param lagrange_update: How λ(s) is trained, one of :data:`LAGRANGE_UPDATES`: ``"gradient"`` minimises Eq. (11)
        with λ's optimizer (the paper's); ``"dual_ascent"`` regresses λ's network onto its projected dual-ascent iterate
        (:func:`dual_ascent_lagrange_loss`; give λ a learning rate that lets it follow, e.g. the actor's)
    :param lagrange_step_size: η of ``"dual_ascent"``: how much λ(s) rises per update where the constraint is violated
        by its whole tolerance (and falls where π(s) = μβ(s))
    :param lagrange_floor: Least λ(s) of ``"dual_ascent"`` (> 0: λ = softplus(z) reaches 0 only as z → −∞)
    :param lagrange_ceiling: Largest λ(s) of ``"dual_ascent"``
    :param lagrange_step_bound: The largest |slack/tolerance| one state's ``"dual_ascent"`` step uses, so that λ(s)
        moves by at most η·bound per update (:func:`dual_ascent_lagrange_loss`); None leaves it unbounded
    :param lagrange_proportional_gain: K_p of :func:`proportional_lagrange`: when set, the actor's loss uses
        ``max(0, λ(s) + K_p·slack(s)/tolerance(s))`` of its current action instead of λ(s); None uses λ(s) (the paper's)
    :param fixed_lambda: When set, λ(s) is this constant and the Lagrange network is not trained
        (the paper's "constant λ" ablation)
    :param bc_term: When False, the actor loss is −Q alone (the "w/o BC" ablation)
    :param rl_term: When False, the actor loss is ‖π − μβ‖² alone (the "w/o RL" ablation)
    :param demonstrations: Id of a local Minari dataset whose episodes fill D_I when the model is created
        (not again on ``load``: D_I has its own save/load)
    :param intervention_info_keys: The (flag, executed action) info keys of a person's takeover; None reads both
        known conventions, ours / HIL-SERL's (``intervened``, ``intervene_action``) and LeRobot's / gym-hil's
        (``is_intervention``, ``teleop_action``)
    :param expect_interventions: Whether the env has a copilot that takes over: a warning is given once if no takeover
        arrives within the first 1,000 env steps (keys unknown to the model are named whether or not this is set)
    :param image_augmentation_pad: DrQ's random shift of the learner batch's camera images by up to this many pixels
        (observations and next observations, for critic and actor); 0 switches it off, and state-only observations
        refuse any other value
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: The log location for TensorBoard (if None, no logging)
    :param policy_kwargs: Additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 no output, 1 info, 2 debug
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    RESUMED_COUNTERS: ClassVar[tuple[str, ...]] = (
        *InterventionMixin.RESUMED_COUNTERS,
        "n_behavior_updates",
        "n_lagrange_updates",
        "_behavior_rounds_done",
        "_behavior_pretrain_pending",
        "_actor_pretrained",
    )
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: SiLRIPolicy
    behavior: BehaviorNetwork
    lagrange: LagrangeNetwork
    gripper: GripperNetwork | None

    def __init__(
        self,
        policy: str | type[SiLRIPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.97,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_policy_noise: float = 0.05,
        target_noise_clip: float | None = None,
        exploration_noise_std: float = 0.05,
        intervention_buffer_size: int = 200_000,
        intervention_batch_size: int = 128,
        kappa: float | str = "auto",
        constraint_relaxation: float = 0.2,
        behavior_pretrain_steps: int = 500,
        behavior_update_interval: int = 50,
        behavior_gradient_steps: int = 50,
        critic_updates_per_step: int = 2,
        target_update: str = "critic_step",
        actor_pretrain_steps: int = 500,
        max_grad_norm: float | None = 40.0,
        behavior_batch_size: int = 256,
        constraint_distance: str = "norm",
        constraint_quantile: float = 0.9,
        lagrange_update: str = "gradient",
        lagrange_step_size: float = 0.01,
        lagrange_floor: float = 1e-3,
        lagrange_ceiling: float = 10.0,
        lagrange_step_bound: float | None = None,
        lagrange_proportional_gain: float | None = None,
        fixed_lambda: float | None = None,
        bc_term: bool = True,
        rl_term: bool = True,
        demonstrations: str | None = None,
        intervention_info_keys: tuple[str, str] | None = None,
        expect_interventions: bool = False,
        image_augmentation_pad: int = 0,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        if kappa != "auto" and not (isinstance(kappa, int | float) and kappa >= 0):
            raise ValueError(f"kappa must be 'auto' or a non-negative number, got {kappa!r}")
        if fixed_lambda is not None and fixed_lambda < 0:
            raise ValueError(f"fixed_lambda must be >= 0 (it is a Lagrange multiplier), got {fixed_lambda}")
        if not (bc_term or rl_term):
            raise ValueError("bc_term and rl_term cannot both be False: the actor would have no loss")
        for name, value in (
            ("behavior_update_interval", behavior_update_interval),
            ("behavior_batch_size", behavior_batch_size),
        ):
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if constraint_distance not in CONSTRAINT_DISTANCES:
            raise ValueError(f"constraint_distance must be one of {CONSTRAINT_DISTANCES}, got {constraint_distance!r}")
        if actor_pretrain_steps < 0:
            raise ValueError(f"actor_pretrain_steps must be >= 0, got {actor_pretrain_steps}")
        if not 0.0 < constraint_quantile < 1.0:
            raise ValueError(f"constraint_quantile must be a probability strictly between 0 and 1, got {constraint_quantile}")
        if lagrange_update not in LAGRANGE_UPDATES:
            raise ValueError(f"lagrange_update must be one of {LAGRANGE_UPDATES}, got {lagrange_update!r}")
        if not 0.0 < lagrange_floor < lagrange_ceiling:
            raise ValueError(f"need 0 < lagrange_floor < lagrange_ceiling, got {lagrange_floor} and {lagrange_ceiling}")
        if lagrange_step_size <= 0:
            raise ValueError(f"lagrange_step_size must be > 0, got {lagrange_step_size}")
        if lagrange_step_bound is not None and lagrange_step_bound <= 0:
            raise ValueError(f"lagrange_step_bound must be > 0 or None (unbounded), got {lagrange_step_bound}")
        if lagrange_proportional_gain is not None and lagrange_proportional_gain <= 0:
            raise ValueError(
                f"lagrange_proportional_gain must be > 0 or None (the actor then uses λ(s)), got {lagrange_proportional_gain}"
            )
        if lagrange_proportional_gain is not None and fixed_lambda is not None:
            raise ValueError("lagrange_proportional_gain needs a learned λ(s): drop it or fixed_lambda")
        # Set before the base builds the model: _setup_model and the demonstrations' β pre-training read them.
        self.kappa = kappa
        self.constraint_relaxation = constraint_relaxation
        self.behavior_pretrain_steps = behavior_pretrain_steps
        self.behavior_update_interval = behavior_update_interval
        self.behavior_gradient_steps = behavior_gradient_steps
        self.actor_pretrain_steps = actor_pretrain_steps
        self.behavior_batch_size = behavior_batch_size
        self.constraint_distance = constraint_distance
        self.constraint_quantile = constraint_quantile
        self.lagrange_update = lagrange_update
        self.lagrange_step_size = lagrange_step_size
        self.lagrange_floor = lagrange_floor
        self.lagrange_ceiling = lagrange_ceiling
        self.lagrange_step_bound = lagrange_step_bound
        self.lagrange_proportional_gain = lagrange_proportional_gain
        self.fixed_lambda = fixed_lambda
        self.bc_term = bc_term
        self.rl_term = rl_term
        # β-schedule state, saved with the model.
        self.n_behavior_updates = 0
        self.n_lagrange_updates = 0
        self._behavior_rounds_done = 0
        self._behavior_pretrain_pending = False
        self._actor_pretrained = False
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            exploration_noise_std=exploration_noise_std,
            intervention_buffer_size=intervention_buffer_size,
            intervention_batch_size=intervention_batch_size,
            critic_updates_per_step=critic_updates_per_step,
            target_update=target_update,
            max_grad_norm=max_grad_norm,
            demonstrations=demonstrations,
            intervention_info_keys=intervention_info_keys,
            expect_interventions=expect_interventions,
            image_augmentation_pad=image_augmentation_pad,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def _setup_model(self) -> None:
        super()._setup_model()
        # Resolved once, as SAC resolves its "auto" entropy coefficient: κ as used in the losses (the number of
        # continuous action dims when kappa="auto"), and χ²_k(q) of the standardized constraint.
        self.kappa_value = float(self.policy.n_continuous_actions if self.kappa == "auto" else self.kappa)
        self._chi2_bound = chi2_quantile(self.policy.n_continuous_actions, self.constraint_quantile)

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.behavior = self.policy.behavior
        self.lagrange = self.policy.lagrange

    @property
    def imitation_ready(self) -> bool:
        """Whether β has been fitted at least once, so that the constraint towards it means something."""
        return self.bc_term and self.n_behavior_updates > 0

    # ------------------------------------------------------------------ data

    def _on_demonstrations_added(self, n_transitions: int) -> None:
        self._behavior_pretrain_pending = True

    def _on_intervention_buffer_loaded(self) -> None:
        # A D_I loaded into a never-fitted model is pre-trained on, like demonstrations.
        if self.n_behavior_updates == 0 and self.intervention_buffer.size() > 0:
            self._behavior_pretrain_pending = True

    # ------------------------------------------------------------------ learning

    def train_behavior(self, gradient_steps: int) -> None:
        """
        Fit β (Eq. 12) and the gripper head, if any, on the intervention buffer D_I alone.

        :param gradient_steps: Number of β steps
        """
        if self.intervention_buffer.size() == 0:
            return
        n_continuous = self.policy.n_continuous_actions
        losses, gripper_losses = [], []
        for _ in range(gradient_steps):
            data = self.intervention_buffer.sample(self.behavior_batch_size, env=self._vec_normalize_env)
            mean, std = self.behavior(data.observations)
            loss = behavior_nll_loss(mean, std, data.actions[:, :n_continuous])
            self._optimize(loss, self.behavior.optimizer)
            losses.append(loss.detach())
            if self.gripper is not None:
                gripper_losses.append(self._gripper_step(data))
            self.n_behavior_updates += 1
        for key, value in statistic_means({"behavior_loss": losses, "gripper_loss": gripper_losses}).items():
            self.logger.record(f"train/{key}", value)

    def pretrain_actor(self, gradient_steps: int) -> None:
        """
        Behavior cloning of the actor on D_I, ``mean ‖π(s) − a_human‖²``, then the target actor copied from it:
        the released code's warm start before online learning (not in the paper).

        :param gradient_steps: Number of actor steps
        """
        from sb3_silri.hg_dagger.hg_dagger import behavior_cloning_loss

        n_continuous = self.policy.n_continuous_actions
        losses = []
        for _ in range(gradient_steps):
            data = self.intervention_buffer.sample(self.behavior_batch_size, env=self._vec_normalize_env)
            loss = behavior_cloning_loss(self.actor(data.observations)[:, :n_continuous], data.actions[:, :n_continuous])
            self._optimize(loss, self.actor.optimizer)
            losses.append(loss.detach())
            self.n_pretrain_updates += 1
        self.actor_target.load_state_dict(self.actor.state_dict())
        self._actor_pretrained = True
        for key, value in statistic_means({"actor_pretrain_loss": losses}).items():
            self.logger.record(f"train/{key}", value)

    def _train_behavior_on_schedule(self) -> None:
        if self.intervention_buffer.size() == 0:
            return
        if self._behavior_pretrain_pending:
            self.train_behavior(self.behavior_pretrain_steps)
            self._behavior_pretrain_pending = False
            if self.actor_pretrain_steps > 0 and not self._actor_pretrained:
                self.pretrain_actor(self.actor_pretrain_steps)
            # Interventions already in D_I were part of the pre-training data.
            self._behavior_rounds_done = self.n_online_interventions // self.behavior_update_interval
        rounds_due = self.n_online_interventions // self.behavior_update_interval - self._behavior_rounds_done
        for _ in range(rounds_due):
            self.train_behavior(self.behavior_gradient_steps)
            self._behavior_rounds_done += 1

    def _imitation_targets(self, obs: Any) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        :param obs: Observations of the learner batch
        :return: μβ(s), σβ(s) and λ(s) (the constant one under ``fixed_lambda``), all without gradient
        """
        with th.no_grad():
            behavior_mean, behavior_std = self.behavior(obs)
            if self.fixed_lambda is None:
                lagrange = self.lagrange(obs)
            else:
                lagrange = th.full_like(behavior_mean[:, :1], float(self.fixed_lambda))
        return behavior_mean, behavior_std, lagrange

    def _actor_step(
        self,
        obs: Any,
        behavior_mean: th.Tensor | None,
        lagrange: th.Tensor | None,
        behavior_std: th.Tensor | None = None,
        tolerance: th.Tensor | float | None = None,
    ) -> dict[str, Statistic]:
        """
        One actor update (Eq. 10). Without imitation targets (β not fitted yet, or D_I empty) it is TD3's −Q.

        :param obs: Observations of the learner batch
        :param behavior_mean: μβ(s), or None
        :param lagrange: λ(s), or None; with ``lagrange_proportional_gain`` the loss uses
            :func:`proportional_lagrange` of it at this update's π(s)
        :param behavior_std: σβ(s), used by the standardized constraint and the proportional term
        :param tolerance: The constraint's tolerance at these states, for the proportional term (computed if None)
        :return: Statistics to log
        """
        n_continuous = self.policy.n_continuous_actions
        policy_actions = self.actor(obs)
        q_input = self.policy.with_gripper_command(policy_actions, obs)
        with frozen(self.critic, keep=self.actor):
            q_values = th.min(th.cat(self.critic(obs, q_input), dim=1), dim=1, keepdim=True).values
        stats: dict[str, Statistic] = {}
        if behavior_mean is None or lagrange is None:
            behavior_mean = policy_actions[:, :n_continuous].detach()
            behavior_std = th.ones_like(behavior_mean)
            lagrange = th.zeros_like(q_values)
        elif self.lagrange_proportional_gain is not None:
            # The term reads the actions this update differentiates, so no second actor forward is needed.
            if tolerance is None:
                tolerance = self._constraint_tolerance(behavior_std)
            lagrange = self._proportional_lagrange(
                policy_actions[:, :n_continuous], lagrange, behavior_mean, behavior_std, tolerance
            )
            stats["lambda_actor_mean"] = lagrange.mean()
        loss = actor_loss(
            q_values,
            policy_actions[:, :n_continuous],
            behavior_mean,
            lagrange,
            self.rl_term,
            self.constraint_distance,
            behavior_std,
        )
        self._optimize(loss, self.actor.optimizer)
        self.n_actor_updates += 1
        return {**stats, "actor_loss": loss.detach(), "q_mean": q_values.detach().mean()}

    def _constraint_tolerance(self, behavior_std: th.Tensor) -> th.Tensor | float:
        """
        :param behavior_std: σβ(s), shape (batch, n)
        :return: What the constraint distance may reach: χ²_k(q) (standardized), β's q-spread (spread,
            :func:`spread_quantile`) or κ·σ̄β(s) + c (Eq. 11)
        """
        if self.constraint_distance == "standardized":
            return self._chi2_bound
        if self.constraint_distance == "spread":
            return spread_quantile(behavior_std, self.constraint_quantile)
        return self.kappa_value * behavior_std.mean(dim=1, keepdim=True) + self.constraint_relaxation

    def actor_lagrange(self, obs: Any, lagrange: th.Tensor, behavior_mean: th.Tensor, behavior_std: th.Tensor) -> th.Tensor:
        """
        :param obs: Observations
        :param lagrange: λ(s) there
        :param behavior_mean: μβ(s)
        :param behavior_std: σβ(s)
        :return: The multiplier Eq. (10) weighs the imitation term with: λ(s), or with ``lagrange_proportional_gain``
            :func:`proportional_lagrange` of the actor's current action; without gradient
        """
        if self.lagrange_proportional_gain is None:
            return lagrange
        with th.no_grad():
            actions = self.actor(obs)[:, : self.policy.n_continuous_actions]
        return self._proportional_lagrange(
            actions, lagrange, behavior_mean, behavior_std, self._constraint_tolerance(behavior_std)
        )

    def _proportional_lagrange(
        self,
        actions: th.Tensor,
        lagrange: th.Tensor,
        behavior_mean: th.Tensor,
        behavior_std: th.Tensor,
        tolerance: th.Tensor | float,
    ) -> th.Tensor:
        """:return: :func:`proportional_lagrange` at ``actions`` (π(s) over the continuous dims), without gradient"""
        with th.no_grad():
            distance = constraint_distance(actions.detach(), behavior_mean, self.constraint_distance, behavior_std)
            return proportional_lagrange(lagrange, (distance - tolerance) / tolerance, self.lagrange_proportional_gain)

    def _lagrange_step(
        self,
        obs: Any,
        behavior_mean: th.Tensor,
        behavior_std: th.Tensor,
        tolerance: th.Tensor | float | None = None,
        lagrange: th.Tensor | None = None,
    ) -> dict[str, Statistic]:
        """
        One update of λ(s) (Eq. 11) against the actor as it is after its own update, as in Algorithm 1.
        Under ``fixed_lambda`` nothing is trained and only the constraint statistics are returned.

        :param obs: Observations of the learner batch
        :param behavior_mean: μβ(s)
        :param behavior_std: σβ(s)
        :param tolerance: The constraint's tolerance at these states (computed from σβ if None)
        :param lagrange: λ(s) at ``obs`` with its graph, when the caller has it already (λ has not moved since)
        :return: Statistics to log
        """
        with th.no_grad():
            actions = self.actor(obs)[:, : self.policy.n_continuous_actions]
            distance = constraint_distance(actions, behavior_mean, self.constraint_distance, behavior_std)
            std_mean = behavior_std.mean(dim=1, keepdim=True)
            if tolerance is None:
                tolerance = self._constraint_tolerance(behavior_std)
            slack = distance - tolerance
            violated = slack > 0
        stats: dict[str, Statistic] = {
            "behavior_std_mean": std_mean.mean(),
            "bc_distance": distance.mean(),
            "constraint_slack": slack.mean(),
            # Issue 15's question, batch by batch: is λ higher where the constraint is violated?
            "violated_fraction": violated.float().mean(),
        }
        if self.fixed_lambda is not None:
            return stats
        # One forward of λ's network: its loss's, whose value (before this update) the statistics also read.
        if self.lagrange_update == "dual_ascent":
            logit = self.lagrange.logit(obs)
            lagrange_before = F.softplus(logit.detach())
            loss = dual_ascent_lagrange_loss(
                logit,
                slack,
                tolerance,
                self.lagrange_step_size,
                self.lagrange_floor,
                self.lagrange_ceiling,
                self.lagrange_step_bound,
            )
        else:
            if lagrange is None:
                lagrange = self.lagrange(obs)
            lagrange_before = lagrange.detach()
            if self.constraint_distance in ("standardized", "spread"):
                loss = standardized_lagrange_loss(lagrange, distance, tolerance)
            else:
                loss = lagrange_loss(lagrange, distance, std_mean, self.kappa_value, self.constraint_relaxation)
        # NaN where no state of the batch is violated (satisfied): statistic_means leaves such updates out.
        stats["lambda_where_violated"] = masked_mean(lagrange_before, violated)
        stats["lambda_where_satisfied"] = masked_mean(lagrange_before, ~violated)
        self._optimize(loss, self.lagrange.optimizer)
        self.n_lagrange_updates += 1
        stats["lagrange_loss"] = loss.detach()
        return stats

    @counts_learner_time
    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        self._train_behavior_on_schedule()
        if not self._has_learning_data():
            return

        stats: dict[str, list[Statistic]] = defaultdict(list)
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self._critic_steps(self.critic_updates_per_step, batch_size, stats["critic_loss"])

            imitation = self.imitation_ready and self.intervention_buffer.size() > 0
            if imitation:
                lagrange_graph = None
                if self.fixed_lambda is None and self.lagrange_update == "gradient":
                    # One forward of λ for the actor's weight and λ's own loss: the actor's update does not move λ.
                    with th.no_grad():
                        behavior_mean, behavior_std = self.behavior(data.observations)
                    lagrange_graph = self.lagrange(data.observations)
                    lagrange = lagrange_graph.detach()
                else:
                    behavior_mean, behavior_std, lagrange = self._imitation_targets(data.observations)
                stats["lambda_mean"].append(lagrange.mean())
                stats["lambda_max"].append(lagrange.max())
                # β is fixed during the step, so its tolerance is computed once for the actor's and λ's updates.
                tolerance = self._constraint_tolerance(behavior_std)
                step_stats = self._actor_step(data.observations, behavior_mean, lagrange, behavior_std, tolerance)
                step_stats.update(
                    self._lagrange_step(data.observations, behavior_mean, behavior_std, tolerance, lagrange_graph)
                )
            elif self.rl_term:
                step_stats = self._actor_step(data.observations, None, None)
            else:
                # "w/o RL" has nothing to imitate until β is fitted.
                step_stats = {}
            for key, value in step_stats.items():
                stats[key].append(value)

            if self.target_update == "learner_step":
                self._update_targets()

        self._record_train_stats(stats)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "behavior", "lagrange"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "behavior.optimizer", "lagrange.optimizer"], variables


#: Two complete settings of SiLRI, for ``SiLRI(policy, env, **SILRI_PRESETS[name])`` (and the zoo's ``silri_printed``
#: and ``silri_released`` configs): "printed" is the paper as printed (squared distance, c = 0.1, targets once per
#: learner step as Algorithm 1 orders it), with every other choice it leaves open made as this package first made it
#: (no actor pre-training, no clipping, plain ReLU MLPs, λ's output layer at zero, β batch 128) except the
#: update-to-data ratio: the paper raises it without a number, so both settings take the released code's 2 critic
#: steps per actor step (and so does every method of the benchmark); "released" is
#: what the authors' released code runs where the paper is silent or differs (spec §8): 2 critic steps with the
#: targets after each, 500 actor BC steps, gradient norm 40, LayerNorm + SiLU in every network, λ's output layer
#: orthogonal, β batch 256, the Euclidean-norm distance and c = 0.2.
SILRI_PRESETS: dict[str, dict[str, Any]] = {
    "printed": dict(
        critic_updates_per_step=2,
        target_update="learner_step",
        actor_pretrain_steps=0,
        max_grad_norm=None,
        behavior_batch_size=128,
        constraint_distance="squared",
        constraint_relaxation=0.1,
        policy_kwargs=dict(layer_norm=False, activation_fn=th.nn.ReLU, lagrange_output_init="zero"),
    ),
    "released": dict(
        critic_updates_per_step=2,
        target_update="critic_step",
        actor_pretrain_steps=500,
        max_grad_norm=40.0,
        behavior_batch_size=256,
        constraint_distance="norm",
        constraint_relaxation=0.2,
        policy_kwargs=dict(layer_norm=True, activation_fn=th.nn.SiLU, lagrange_output_init="orthogonal"),
    ),
}
