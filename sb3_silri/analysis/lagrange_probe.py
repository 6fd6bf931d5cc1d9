"""Issue 15's question about a trained λ(s) that stays high on clearly satisfied states: is it holding π inside its
bound (without it π would leave), or is it not needed there and not coming down? Two measurements on fixed states
(``benchmarks/lagrange_probe.py`` is their command line).

- **The critic's counterfactual** (:func:`critic_ascent`): from π(s), follow the critic alone, min-Q(s, a), by
  normalised gradient ascent inside the action box, and read the relative slack r_Q = (‖a_Q − μβ‖² − bound) / bound
  where it ends. r_Q > 0: the RL term alone would take π out of the bound, so a λ that keeps π inside is needed
  (holding). r_Q ≤ 0: the critic itself keeps π inside, so complementary slackness asks for λ ≈ 0 there. Beside it,
  the critic's pull at π(s) along (π − μβ) (positive: outward).
- **The time trace** (:class:`LagrangeProbe`): a training callback that evaluates λ, r and the counterfactual on the
  same states every ``every`` env steps, through the observation normalisation the model uses at that moment, and
  writes them to one ``.npz``. It only reads the model (no gradient into its parameters, no random numbers), so the
  probed run is the run it would have been (``tests/sb3-silri/analysis/test_lagrange_probe.py``).

The states are the ones ``constraint_by_phase`` uses: the run's simulated human drives ``episodes`` episodes of the
task from a fixed seed (:func:`human_states`), so the same states are probed at every time and in every run.
"""

import collections
import pathlib
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

#: Per-state quantities :func:`probe` returns, one array of shape (states,) each.
PROBE_FIELDS = (
    "lagrange",
    "actor_lagrange",
    "relative_slack",
    "tolerance",
    "distance",
    "behavior_std_mean",
    "critic_relative_slack",
    "critic_outward_pull",
    "imitation_pull",
)
#: What counts as "clearly satisfied and held high" in :func:`held_high_summary`: r < −0.5 (the distance under half its
#: bound, constraint_by_phase's clearly inactive group) with λ ≥ 0.3 (30 times the floor region the trained transport
#: reaches, 0.01, and over half the third variant's approach median where r < −0.5 was 0.81).
CLEARLY_SATISFIED = -0.5
HELD_HIGH = 0.3
#: The critic's counterfactual as declared for issue 15's probe: 50 normalised ascent steps of length 0.04 (the action
#: box is [−1, 1], so the ascent can cross it once over).
ASCENT_STEPS = 50
ASCENT_STEP_LENGTH = 0.04


def human_states(task: str, profile: str, episodes: int, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """
    :param task: A silri_envs task name (``FetchPush``)
    :param profile: The copilot profile whose simulated human drives
    :param episodes: Episodes driven
    :param seed: Seed of the human and of the first reset (episode i resets with ``seed + i``)
    :return: The raw (not normalised) observations of every visited state, stacked per key, and the human's task
        phase in each
    """
    from sb3_silri.analysis.constraint import human_rollout

    observations: dict[str, list[np.ndarray]] = collections.defaultdict(list)
    phases = []
    for obs, phase in human_rollout(task, profile, episodes, seed):
        phases.append(phase)
        for key, value in obs.items():
            observations[key].append(np.asarray(value, dtype=np.float32))
    return {key: np.stack(values) for key, values in observations.items()}, np.array(phases)


def critic_ascent(
    critic_value: Any, start: th.Tensor, steps: int, step_length: float, low: float = -1.0, high: float = 1.0
) -> th.Tensor:
    """
    Normalised gradient ascent on a critic in action space: ``a ← clip(a + α·∇Q/‖∇Q‖, low, high)``, ``steps`` times,
    for every state at once. Each step moves a state's action by α (less where the box clips it), whatever the
    critic's scale, so ``steps · α`` bounds how far the counterfactual may go; near a maximum it oscillates within α.

    :param critic_value: Maps actions, shape (states, n), to Q, shape (states,) or (states, 1), differentiably
    :param start: The actions to start from, shape (states, n)
    :param steps: Ascent steps
    :param step_length: α
    :param low: Lower edge of the action box
    :param high: Upper edge of the action box
    :return: The actions where the ascent ends, shape (states, n), without gradient
    """
    actions = start.detach().clone()
    for _ in range(steps):
        actions.requires_grad_(True)
        with th.enable_grad():
            (gradient,) = th.autograd.grad(critic_value(actions).sum(), actions)
        with th.no_grad():
            norm = gradient.norm(dim=1, keepdim=True)
            direction = th.where(norm > 0, gradient / norm.clamp_min(1e-12), th.zeros_like(gradient))
            actions = (actions + step_length * direction).clamp(low, high)
    return actions.detach()


def probe(
    model: Any, normalized_obs: dict[str, np.ndarray] | np.ndarray, ascent_steps: int, ascent_step_length: float
) -> dict[str, np.ndarray]:
    """
    :param model: A SiLRI model
    :param normalized_obs: States as the model's networks see them (normalised with the model's current statistics)
    :param ascent_steps: Steps of :func:`critic_ascent`
    :param ascent_step_length: Its α
    :return: :data:`PROBE_FIELDS` per state: λ(s); the multiplier the actor uses (λ(s), or its proportional form,
        :meth:`sb3_silri.SiLRI.actor_lagrange`); r = slack / tolerance; the tolerance and the distance of the model's
        constraint; σ̄β(s); r_Q, the relative slack where the critic's ascent from π(s) ends; the critic's gradient at
        π(s) along the unit vector (π − μβ)/‖π − μβ‖; and the actor's imitation gradient there, 2λ‖π − μβ‖ (the
        squared distance's: what the outward pull must match where π sits still)
    """
    policy = model.policy
    if isinstance(normalized_obs, dict):
        tensor = {key: th.as_tensor(value, dtype=th.float32, device=model.device) for key, value in normalized_obs.items()}
    else:
        tensor = th.as_tensor(normalized_obs, dtype=th.float32, device=model.device)
    n_continuous = policy.n_continuous_actions
    with th.no_grad():
        full_actions = policy.actor(tensor)
        actions = full_actions[:, :n_continuous]
        mean, std = policy.behavior(tensor)
        lagrange = policy.lagrange(tensor)
        actor_lagrange = model.actor_lagrange(tensor, lagrange, mean, std)
        tolerance = model.constraint.tolerance(std)
        distance = model.constraint.distance(actions, mean, std)

    def critic_value(continuous: th.Tensor) -> th.Tensor:
        joined = th.cat([continuous, full_actions[:, n_continuous:]], dim=1)
        q_input = policy.with_gripper_command(joined, tensor)
        return th.min(th.cat(policy.critic(tensor, q_input), dim=1), dim=1).values

    ascended = critic_ascent(critic_value, actions, ascent_steps, ascent_step_length)
    actions_for_grad = actions.clone().requires_grad_(True)
    with th.enable_grad():
        (gradient,) = th.autograd.grad(critic_value(actions_for_grad).sum(), actions_for_grad)
    with th.no_grad():
        tolerance_column = th.as_tensor(tolerance, dtype=actions.dtype).expand_as(distance)
        ascended_distance = model.constraint.distance(ascended, mean, std)
        offset = actions - mean
        offset_norm = offset.norm(dim=1, keepdim=True)
        outward = th.where(offset_norm > 0, (gradient * offset).sum(dim=1, keepdim=True) / offset_norm.clamp_min(1e-12), 0.0)
        values = {
            "lagrange": lagrange,
            "actor_lagrange": actor_lagrange,
            "relative_slack": (distance - tolerance_column) / tolerance_column,
            "tolerance": tolerance_column,
            "distance": distance,
            "behavior_std_mean": std.mean(dim=1, keepdim=True),
            "critic_relative_slack": (ascended_distance - tolerance_column) / tolerance_column,
            "critic_outward_pull": outward,
            "imitation_pull": 2.0 * lagrange * offset_norm,
        }
    return {key: value.reshape(-1).cpu().numpy().astype(np.float64) for key, value in values.items()}


def normalize(model: Any, raw_obs: dict[str, np.ndarray] | np.ndarray) -> dict[str, np.ndarray] | np.ndarray:
    """:return: ``raw_obs`` as the model's networks see them now (its VecNormalize's current statistics, if any)"""
    vec_normalize = model.get_vec_normalize_env()
    return raw_obs if vec_normalize is None else vec_normalize.normalize_obs(raw_obs)


class LagrangeProbe(BaseCallback):
    """
    :func:`probe` on fixed states every ``every`` env steps of training (and once at the end), written to ``output``
    as ``env_steps`` (probes,), ``phases`` (states,), each of :data:`PROBE_FIELDS` as (probes, states), and the
    model's ``lagrange_floor`` and ``lagrange_ceiling`` (what :func:`tracking_agreement` needs to know which λ cannot
    move). The file is rewritten after every probe, so an interrupted run keeps what it measured.

    :param states: ``.npz`` of raw observations (``obs/<key>`` per key of a Dict space, or ``obs``) and ``phases``
        (:func:`save_states`)
    :param output: ``.npz`` to write
    :param every: Env steps between probes
    :param ascent_steps: Steps of the critic's counterfactual ascent
    :param ascent_step_length: Its α
    :param verbose: Verbosity
    """

    def __init__(
        self,
        states: str,
        output: str,
        every: int = 250,
        ascent_steps: int = ASCENT_STEPS,
        ascent_step_length: float = ASCENT_STEP_LENGTH,
        verbose: int = 0,
    ):
        super().__init__(verbose)
        if every < 1:
            raise ValueError(f"LagrangeProbe: every must be at least 1 env step, got {every}")
        self.raw_obs, self.phases = load_states(states)
        self.output = output
        self.every = every
        self.ascent_steps = ascent_steps
        self.ascent_step_length = ascent_step_length
        self.env_steps: list[int] = []
        self.records: dict[str, list[np.ndarray]] = collections.defaultdict(list)

    def _on_training_start(self) -> None:
        if not hasattr(self.model, "lagrange"):
            raise TypeError(f"LagrangeProbe needs a SiLRI model (with λ and β), got {type(self.model).__name__}")

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.record()
        return True

    def _on_training_end(self) -> None:
        if not self.env_steps or self.env_steps[-1] != self.num_timesteps:
            self.record()

    def record(self) -> None:
        """Probe the model now and rewrite the output file."""
        if not self.model.imitation_ready:
            return  # β not fitted yet: there is no constraint to probe
        values = probe(self.model, normalize(self.model, self.raw_obs), self.ascent_steps, self.ascent_step_length)
        self.env_steps.append(self.num_timesteps)
        for key in PROBE_FIELDS:
            self.records[key].append(values[key])
        path = pathlib.Path(self.output)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial.npz")
        np.savez(
            partial,
            env_steps=np.array(self.env_steps),
            phases=self.phases,
            lagrange_floor=getattr(self.model.lagrange_update, "floor", np.nan),
            lagrange_ceiling=getattr(self.model.lagrange_update, "ceiling", np.nan),
            **{key: np.stack(value) for key, value in self.records.items()},
        )
        partial.replace(path)


def save_states(path: pathlib.Path, raw_obs: dict[str, np.ndarray] | np.ndarray, phases: np.ndarray) -> None:
    """Write probe states for :class:`LagrangeProbe` (raw observations and phases)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"obs/{key}": value for key, value in raw_obs.items()} if isinstance(raw_obs, dict) else {"obs": raw_obs}
    np.savez(path, phases=phases, **arrays)


def load_states(path: str | pathlib.Path) -> tuple[dict[str, np.ndarray] | np.ndarray, np.ndarray]:
    """:return: The raw observations and phases :func:`save_states` wrote"""
    with np.load(path) as file:
        if "obs" in file.files:
            raw_obs: dict[str, np.ndarray] | np.ndarray = file["obs"]
        else:
            raw_obs = {name.split("/", 1)[1]: file[name] for name in file.files if name.startswith("obs/")}
        return raw_obs, file["phases"]


def held_high_summary(values: dict[str, np.ndarray], phases: np.ndarray) -> dict[str, dict[str, float | int | None]]:
    """
    The counterfactual on one probe (one time): per phase and over all states, the states that are clearly satisfied
    (r < :data:`CLEARLY_SATISFIED`) with λ ≥ :data:`HELD_HIGH`, and of those the share whose critic ascent leaves
    the bound (r_Q > 0: holding) and their median outward pull and imitation pull; the same share over the clearly
    satisfied states with lower λ, for comparison.

    :param values: :data:`PROBE_FIELDS`, each of shape (states,)
    :param phases: The phase of each state
    :return: Per phase (and ``"all"``)
    """
    summary: dict[str, dict[str, float | int | None]] = {}
    satisfied = values["relative_slack"] < CLEARLY_SATISFIED
    high = values["lagrange"] >= HELD_HIGH
    leaves = values["critic_relative_slack"] > 0
    for phase in [*dict.fromkeys(phases.tolist()), "all"]:
        here = np.ones_like(satisfied) if phase == "all" else phases == phase
        held, low = here & satisfied & high, here & satisfied & ~high
        summary[str(phase)] = {
            "states": int(here.sum()),
            "clearly_satisfied_held_high": int(held.sum()),
            "held_high_critic_leaves_bound": float(leaves[held].mean()) if held.any() else None,
            "held_high_outward_pull_median": float(np.median(values["critic_outward_pull"][held])) if held.any() else None,
            "held_high_imitation_pull_median": float(np.median(values["imitation_pull"][held])) if held.any() else None,
            "held_high_critic_relative_slack_median": (
                float(np.median(values["critic_relative_slack"][held])) if held.any() else None
            ),
            "clearly_satisfied_low": int(low.sum()),
            "low_critic_leaves_bound": float(leaves[low].mean()) if low.any() else None,
        }
    return summary


def tracking_agreement(
    lagrange: np.ndarray,
    relative_slack: np.ndarray,
    floor: float,
    ceiling: float,
    margin: float = 0.5,
    persistent: bool = False,
) -> float | None:
    """
    Whether λ follows its own dual-ascent targets on the probed states: over consecutive probes t → t + 1 and states
    with |r(t)| > ``margin``, the share where λ moved the way the state's own slack asks (up where r > 0, down where
    r < 0). 1: λ(s) follows s's own constraint; 0.5 or less: something else (its neighbours' targets) moves it.
    A λ at the floor or the ceiling that is asked to go further cannot move and is left out.

    :param lagrange: λ, shape (probes, states)
    :param relative_slack: r, shape (probes, states)
    :param floor: The run's ``lagrange_floor``
    :param ceiling: The run's ``lagrange_ceiling``
    :param margin: The least |r| that counts as a clear request
    :param persistent: Count only requests that are still clear, with the same sign, at the next probe (the state's
        slack may change sign between two probes, and then its λ was asked both ways)
    :return: The share, or None where no pair qualifies
    """
    change = np.diff(lagrange, axis=0)
    request = relative_slack[:-1]
    clear = np.abs(request) > margin
    if persistent:
        following = relative_slack[1:]
        clear &= (np.abs(following) > margin) & (np.sign(following) == np.sign(request))
    # A request beyond the dual ascent's floor or ceiling cannot be followed. λ's network only approaches them (its
    # targets are clipped there), so "at" means within half the floor above it or 0.1 % below the ceiling.
    stuck = ((request < 0) & (lagrange[:-1] <= 1.5 * floor)) | ((request > 0) & (lagrange[:-1] >= 0.999 * ceiling))
    counted = clear & ~stuck
    if not counted.any():
        return None
    return float((np.sign(change[counted]) == np.sign(request[counted])).mean())


def longest_held_high(lagrange: np.ndarray, relative_slack: np.ndarray) -> np.ndarray:
    """
    :param lagrange: λ, shape (probes, states)
    :param relative_slack: r, shape (probes, states)
    :return: Per state, the longest run of consecutive probes in which it was clearly satisfied with λ ≥
        :data:`HELD_HIGH`, shape (states,)
    """
    held = (relative_slack < CLEARLY_SATISFIED) & (lagrange >= HELD_HIGH)
    longest = np.zeros(held.shape[1], dtype=int)
    current = np.zeros(held.shape[1], dtype=int)
    for row in held:
        current = np.where(row, current + 1, 0)
        longest = np.maximum(longest, current)
    return longest
