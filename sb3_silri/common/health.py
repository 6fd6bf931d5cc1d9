"""The learner's health: what Q, λ, β and the networks do, measured on fresh batches without training on them.

More updates per env step can make an off-policy learner worse: its Q overestimates the returns it sees, its
networks lose plasticity (units that never fire, features of low rank), its policy churns between publications. The
probe reads these off the model at a log interval (the metrics callback, TensorBoard ``train/*``) or per episode (the
real-time runner, the split's learner), so that a fall in success can be traced to what came before it.

Definitions:

- overestimation: Q(s, a) of the first critic minus the discounted Monte-Carlo return G of the same D_R transition,
  over the transitions of D_R's latest ``return_window`` rows whose episode ended inside the window (Chen et al.,
  REDQ, 2021, report Q bias this way);
- dormant units: a hidden unit is τ-dormant when its mean absolute activation over the batch, divided by the layer's mean of
  that, is at most τ (Sokar et al., 2023); the fraction over every hidden layer of the critics, at τ = 0.1 and at
  τ = 0 (units that do not fire at all);
- feature rank: srank_δ of the critic's last hidden layer, the smallest k whose top-k singular values hold a 1 − δ
  share of their sum (Kumar et al., 2021);
- churn: the mean L2 distance between two policies' actions on the same observations (one publication to the next).
"""

from typing import Any

import numpy as np
import torch as th

#: The threshold for a dormant unit (a tenth of the layer's mean activity), and Kumar et al.'s δ for the effective rank.
DORMANT_THRESHOLD = 0.1
RANK_DELTA = 0.01


def dormant_fraction(activations: th.Tensor, threshold: float = DORMANT_THRESHOLD) -> float:
    """
    :param activations: One hidden layer's outputs on a batch, shape (batch, units)
    :param threshold: τ: a unit whose normalised mean absolute activation is at most τ is dormant
    :return: The fraction of the layer's units that are dormant
    """
    score = activations.abs().mean(dim=0)
    normalised = score / score.mean().clamp_min(1e-12)
    return float((normalised <= threshold).float().mean())


def feature_rank(features: th.Tensor, delta: float = RANK_DELTA) -> int:
    """
    :param features: A layer's outputs on a batch, shape (batch, units)
    :param delta: δ: the share of the singular values' sum the rank may leave out
    :return: srank_δ: the smallest k with Σ_{i≤k} σ_i ≥ (1 − δ) Σ_i σ_i
    """
    singular = th.linalg.svdvals(features.double())
    if float(singular.sum()) == 0.0:
        return 0
    cumulative = th.cumsum(singular, 0) / singular.sum()
    return int(th.searchsorted(cumulative, th.tensor(1.0 - delta, dtype=cumulative.dtype)).item()) + 1


def discounted_returns(rewards: np.ndarray, episode_ends: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """
    :param rewards: Rewards of consecutive transitions, oldest first
    :param episode_ends: Whether each transition ended its episode (termination or truncation)
    :param gamma: Discount factor
    :return: G_t = Σ_k γ^k r_{t+k} to the episode's end, and whether that end lies inside the given transitions (for
        the latest, unfinished episode the return is not known)
    """
    returns = np.zeros(len(rewards), dtype=np.float64)
    known = np.zeros(len(rewards), dtype=bool)
    following, following_known = 0.0, False
    for step in range(len(rewards) - 1, -1, -1):
        if episode_ends[step]:
            following, following_known = 0.0, True
        following = float(rewards[step]) + gamma * following
        returns[step], known[step] = following, following_known
    return returns, known


def action_churn(previous: th.Tensor, current: th.Tensor) -> float:
    """:return: The mean L2 distance between two policies' actions on the same observations (normalised units)"""
    return float((current - previous).norm(dim=1).mean())


def parameter_norm(module: th.nn.Module) -> float:
    """:return: The L2 norm of all of a module's parameters together"""
    return float(th.sqrt(sum((parameter.detach() ** 2).sum() for parameter in module.parameters())))


def _hidden_activations(network: th.nn.Module, inputs: th.Tensor) -> list[th.Tensor]:
    """The outputs of each activation module of a critic's MLP (its hidden units), in order."""
    captured: list[th.Tensor] = []
    hooks = [
        module.register_forward_hook(lambda _module, _inputs, output: captured.append(output.detach()))
        for module in network.modules()
        if isinstance(module, th.nn.ReLU | th.nn.Tanh | th.nn.ELU | th.nn.LeakyReLU | th.nn.GELU | th.nn.SiLU)
    ]
    try:
        network(inputs)
    finally:
        for hook in hooks:
            hook.remove()
    return captured


def _batch(buffer: Any, model: Any, batch_size: int, rng: np.random.Generator) -> Any:
    """A batch drawn with the probe's own generator: SB3's ``sample`` draws from numpy's global one, which would shift
    every later training batch of the run."""
    size = buffer.buffer_size if buffer.full else buffer.pos
    return buffer._get_samples(rng.integers(0, size, size=batch_size), env=model._vec_normalize_env)


def _recent_rows(buffer: Any, window: int) -> np.ndarray:
    """:return: The indices of a buffer's latest ``window`` rows, oldest first (the ring buffer's order)"""
    size = buffer.size()
    count = min(size, window)
    end = buffer.pos if buffer.full else size
    return (np.arange(end - count, end) % buffer.buffer_size).astype(np.int64)


@th.no_grad()
def critic_health(model: Any, rng: np.random.Generator, batch_size: int = 256, return_window: int = 5_000) -> dict[str, float]:
    """
    :param model: An off-policy model of this package (a TD3- or SAC-style critic with ``n_critics`` Q-networks)
    :param rng: The probe's generator (the run's own random streams are not touched)
    :param batch_size: Transitions of each probe batch
    :param return_window: D_R's latest rows whose Monte-Carlo returns are computed
    :return: Q on a D_R and a D_I batch, Q minus the Monte-Carlo return on D_R's recent finished episodes, the TD
        error and the spread of the critics' targets, dormant units and the feature rank of the critics' hidden
        layers, and the parameter norms
    """
    policy = model.policy
    replay = model.replay_buffer
    stats: dict[str, float] = {}
    if getattr(policy, "critic", None) is None or replay is None or replay.size() == 0:
        return stats  # a model without a critic (HG-DAgger's behaviour cloning), or nothing to measure on yet
    online = _batch(replay, model, batch_size, rng)
    q_online = th.cat(policy.critic(online.observations, online.actions), dim=1)
    stats["q_online_mean"] = float(q_online[:, 0].mean())
    # The critics' disagreement on the same (s, a), and on the targets they bootstrap from.
    stats["q_spread_online"] = float(q_online.std(dim=1).mean()) if q_online.shape[1] > 1 else 0.0
    next_actions = _target_actions(model, online.next_observations)
    next_q = th.cat(policy.critic_target(online.next_observations, next_actions), dim=1)
    stats["target_q_spread"] = float(next_q.std(dim=1).mean()) if next_q.shape[1] > 1 else 0.0
    target = online.rewards + (1 - online.dones) * model.gamma * next_q.min(dim=1, keepdim=True).values
    stats["td_error"] = float((q_online - target).abs().mean())
    intervention = getattr(model, "intervention_buffer", None)
    if intervention is not None and intervention.size() > 0:
        human = _batch(intervention, model, batch_size, rng)
        stats["q_intervention_mean"] = float(policy.critic.q1_forward(human.observations, human.actions).mean())
    rows = _recent_rows(replay, return_window)
    ends = replay.dones[rows, 0] > 0
    if hasattr(replay, "timeouts"):
        ends |= replay.timeouts[rows, 0] > 0
    returns, known = discounted_returns(replay.rewards[rows, 0], ends, model.gamma)
    if known.any():
        chosen = rows[known][np.linspace(0, known.sum() - 1, min(batch_size, int(known.sum()))).astype(np.int64)]
        samples = replay._get_samples(chosen, env=model._vec_normalize_env)
        q = policy.critic.q1_forward(samples.observations, samples.actions).squeeze(1).cpu().numpy()
        g = _returns_of(rows, returns, chosen)
        stats["q_minus_return"] = float(np.mean(q - g))
        stats["monte_carlo_return"] = float(np.mean(g))
    features = policy.critic.extract_features(online.observations, policy.critic.features_extractor)
    inputs = th.cat([features, online.actions], dim=1)
    layers = [_hidden_activations(q_net, inputs) for q_net in policy.critic.q_networks]
    hidden = [layer for network in layers for layer in network]
    if hidden:
        stats["critic_dormant_fraction"] = float(np.mean([dormant_fraction(layer) for layer in hidden]))
        stats["critic_dead_fraction"] = float(np.mean([dormant_fraction(layer, threshold=0.0) for layer in hidden]))
        stats["critic_feature_rank"] = float(np.mean([feature_rank(network[-1]) for network in layers if network]))
    stats["critic_parameter_norm"] = parameter_norm(policy.critic)
    stats["actor_parameter_norm"] = parameter_norm(policy.actor)
    return stats


def _returns_of(rows: np.ndarray, returns: np.ndarray, chosen: np.ndarray) -> np.ndarray:
    """:return: The returns of the ``chosen`` buffer rows, ``returns`` being those of ``rows``"""
    position = {int(row): index for index, row in enumerate(rows)}
    return np.array([returns[position[int(row)]] for row in chosen])


def _target_actions(model: Any, next_observations: Any) -> th.Tensor:
    """The actions the critics' targets are taken at: the target actor's (TD3-style) or a policy sample (SAC-style)."""
    policy = model.policy
    actor_target = getattr(policy, "actor_target", None)
    if actor_target is None:  # SAC-style: the policy's mean action (a sample would draw from torch's generator)
        return policy.actor(next_observations, deterministic=True)
    actions = actor_target(next_observations)
    with_gripper = getattr(policy, "with_gripper_command", None)
    return with_gripper(actions, next_observations) if with_gripper is not None else actions


@th.no_grad()
def human_side_health(model: Any, rng: np.random.Generator, batch_size: int = 256) -> dict[str, float]:
    """
    :return: λ(s) and β's log-std summaries on a D_R batch, for a model with a multiplier and a behavior network
        (SiLRI; nothing for the others)
    """
    policy = model.policy
    lagrange, behavior = getattr(policy, "lagrange", None), getattr(policy, "behavior", None)
    if lagrange is None or behavior is None or model.replay_buffer is None or model.replay_buffer.size() == 0:
        return {}
    observations = _batch(model.replay_buffer, model, batch_size, rng).observations
    multiplier = lagrange(observations)
    _, std = behavior(observations)
    log_std = th.log(std)
    return {
        "lambda_mean": float(multiplier.mean()),
        "lambda_max": float(multiplier.max()),
        "behavior_log_std_mean": float(log_std.mean()),
        "behavior_log_std_min": float(log_std.min()),
    }


class HealthProbe:
    """
    Measures a model's health on batches of its own buffers, drawn with a generator of its own, in evaluation mode
    (no gradient, no batch-norm update): measuring does not change the run it measures.

    :param batch_size: Transitions of each probe batch
    :param return_window: D_R's latest rows whose Monte-Carlo returns are computed
    :param seed: Seed of the probe's generator
    """

    def __init__(self, batch_size: int = 256, return_window: int = 5_000, seed: int = 0):
        self.batch_size = batch_size
        self.return_window = return_window
        self.rng = np.random.default_rng(seed)

    def measure(self, model: Any) -> dict[str, float]:
        """
        :param model: An off-policy model of this package
        :return: :func:`critic_health`, :func:`human_side_health` and the last learner step's gradient norms (before
            clipping: ``<network>_grad_norm``), by name
        """
        was_training = model.policy.training
        model.policy.set_training_mode(False)
        try:
            stats = critic_health(model, self.rng, self.batch_size, self.return_window)
            stats.update(human_side_health(model, self.rng, self.batch_size))
        finally:
            model.policy.set_training_mode(was_training)
        for name, norm in getattr(model, "last_grad_norms", {}).items():
            stats[f"{name}_grad_norm"] = float(norm)
        return stats
