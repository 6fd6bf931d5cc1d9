"""scaling_kwargs' mechanisms: the TD target's minimum over a random subset of the critic ensemble, drawn afresh for
every update, resets that are trained back on D_R ∪ D_I before the robot runs them, weight decay and DroQ's critic
dropout; for SiLRI and HIL-SERL."""

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_silri import HILSERL, SiLRI
from sb3_silri.common.losses import td_loss
from sb3_silri.common.scaling import Scaling, decay_weights, reinitialise


def pendulum_model(algorithm, **kwargs):
    return algorithm(
        "MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=25), learning_starts=10, buffer_size=500, seed=0, **kwargs
    )


def test_the_subset_is_m_distinct_critics_drawn_afresh_each_time():
    scaling = Scaling(n_critics=10, target_critics=2, seed=0)
    values = tuple(th.full((3, 1), float(index)) for index in range(10))
    subsets = set()
    for _ in range(50):
        chosen = scaling.target_subset(values)
        assert len(chosen) == 2 and len(set(scaling.last_subset)) == 2
        assert [float(value[0]) for value in chosen] == list(scaling.last_subset)
        subsets.add(scaling.last_subset)
    assert len(subsets) > 20  # of the 45 pairs
    assert Scaling(n_critics=2).target_subset(values[:2]) == values[:2]  # off: every critic, as SB3's TD3 and SAC


def test_settings_out_of_range_are_refused_with_the_fix():
    with pytest.raises(ValueError, match=r"target_critics must be between 1 and the policy's n_critics \(2\), got 3: give"):
        pendulum_model(SiLRI, scaling_kwargs=dict(target_critics=3))
    with pytest.raises(ValueError, match=r"scaling_kwargs \['resets'\] are not settings; it takes"):
        pendulum_model(HILSERL, scaling_kwargs=dict(resets=1))
    with pytest.raises(ValueError, match="reset_interval must be >= 1"):
        pendulum_model(SiLRI, scaling_kwargs=dict(reset_interval=0))


@pytest.mark.parametrize("algorithm", [SiLRI, HILSERL], ids=lambda a: a.__name__)
def test_the_td_target_is_the_minimum_over_the_drawn_subset(algorithm):
    model = pendulum_model(algorithm, scaling_kwargs=dict(target_critics=2, seed=1), policy_kwargs=dict(n_critics=5))
    model.learn(30)
    assert len(model.critic.q_networks) == 5
    drawn = []
    original = model.scaling.target_subset

    def recording(next_q_values):
        chosen = original(next_q_values)
        drawn.append(model.scaling.last_subset)
        return chosen

    model.scaling.target_subset = recording
    model.train(10, batch_size=32)
    critic_updates = 10 * model.critic_updates_per_step
    assert len(drawn) == critic_updates and len(set(drawn)) > 1


def test_the_loss_takes_the_subsets_minimum():
    current = (th.zeros(4, 1),)
    everything = tuple(th.full((4, 1), value) for value in (5.0, 1.0, 3.0, 2.0))
    scaling = Scaling(n_critics=4, target_critics=2, seed=0)
    subset = scaling.target_subset(everything)
    smallest = min(float(everything[index][0]) for index in scaling.last_subset)
    loss = td_loss(current, subset, th.zeros(4, 1), th.zeros(4, 1), 1.0)
    assert float(loss) == pytest.approx(smallest**2)


def test_a_frozen_encoder_is_kept_and_the_trainable_layers_start_afresh():
    network = th.nn.Sequential(th.nn.Linear(3, 4), th.nn.Linear(4, 2))
    network[0].requires_grad_(False)
    frozen, trainable = network[0].weight.clone(), network[1].weight.clone()
    th.manual_seed(123)
    reinitialise(network)
    assert th.equal(network[0].weight, frozen) and not th.equal(network[1].weight, trainable)


class ActorAtEachStep(BaseCallback):
    """The actor's weights the env steps were taken with (after each step's train call)."""

    def __init__(self):
        super().__init__()
        self.seen: list[th.Tensor] = []

    def _on_step(self) -> bool:
        self.seen.append(th.cat([p.detach().flatten().clone() for p in self.model.actor.parameters()]))
        return True


@pytest.mark.parametrize("algorithm", [SiLRI, HILSERL], ids=lambda a: a.__name__)
def test_a_reset_is_caught_up_before_the_robot_runs_it(algorithm, tmp_path):
    model = pendulum_model(algorithm, scaling_kwargs=dict(reset_interval=40, reset_catch_up=15))
    fresh_weights = []
    import sb3_silri.common.learner_steps as learner_steps

    original = learner_steps.reset_networks

    def recording(networks):
        original(networks)
        fresh_weights.append(th.cat([p.detach().flatten().clone() for p in model.actor.parameters()]))
        critic, critic_target = networks[1]
        assert all(th.equal(a, b) for a, b in zip(critic.parameters(), critic_target.parameters(), strict=True))
        assert not any(critic.optimizer.state.values())  # the moments start over with the weights

    learner_steps.reset_networks = recording
    try:
        seen = ActorAtEachStep()
        model.learn(100, callback=seen)
    finally:
        learner_steps.reset_networks = original
    # 90 learner steps (learning starts at 10): resets after the 40th and 80th, each followed by 15 catch-up steps.
    assert model.n_resets == 2 and model.n_catch_up_updates == 30 and model._n_updates == 90 + 30
    assert len(fresh_weights) == 2
    for fresh in fresh_weights:
        assert not any(th.equal(fresh, weights) for weights in seen.seen)  # no env step ran a fresh actor
    # The counters are a checkpoint's, and a saved model keeps its schedule.
    counters = model.resumed_counters()
    assert counters["n_resets"] == 2 and counters["n_catch_up_updates"] == 30
    model.save(tmp_path / "model")
    loaded = algorithm.load(tmp_path / "model")
    assert loaded.n_resets == 2 and loaded.scaling.reset_interval == 40 and loaded.scaling.reset_catch_up == 15


def test_decay_shrinks_every_parameter_by_its_groups_learning_rate_times_the_decay():
    weights = th.nn.Parameter(th.tensor([2.0, -1.0]))
    optimizer = th.optim.Adam([weights], lr=0.1)
    decay_weights(optimizer, 0.5)
    assert weights.detach().tolist() == pytest.approx([2.0 * 0.95, -1.0 * 0.95])
    with pytest.raises(ValueError, match=r"weight_decay must be >= 0 \(0 switches it off\), got -0.1"):
        pendulum_model(SiLRI, scaling_kwargs=dict(weight_decay=-0.1))


@pytest.mark.parametrize("algorithm", [SiLRI, HILSERL], ids=lambda a: a.__name__)
def test_weight_decay_acts_on_the_actor_and_critics_steps_and_nothing_else(algorithm):
    model = pendulum_model(algorithm, scaling_kwargs=dict(weight_decay=2.0), learning_rate=0.01)

    def step_with_zero_gradient(network):
        # A zero gradient leaves Adam's step at exactly zero: what moves the weights is the decay alone.
        before = [parameter.detach().clone() for parameter in network.parameters()]
        model._optimize(sum(parameter.sum() for parameter in network.parameters()) * 0.0, network.optimizer)
        return before, list(network.parameters())

    for network in (model.actor, model.critic):
        before, after = step_with_zero_gradient(network)
        for old, new in zip(before, after, strict=True):
            assert th.allclose(new, old * (1.0 - 0.01 * 2.0), atol=1e-7)
    if algorithm is SiLRI:  # λ(s) and β keep their weights
        for network in (model.policy.lagrange, model.policy.behavior):
            before, after = step_with_zero_gradient(network)
            assert all(th.equal(old, new) for old, new in zip(before, after, strict=True))
    model.learn(30)  # and the schedule runs through learning without a change in shape
    assert model.scaling.weight_decay == 2.0


@pytest.mark.parametrize("algorithm", [SiLRI, HILSERL], ids=lambda a: a.__name__)
def test_critic_dropout_is_droqs_active_in_the_updates_and_off_in_the_targets(algorithm, tmp_path):
    model = pendulum_model(algorithm, policy_kwargs=dict(critic_dropout=0.5))
    layers = [type(layer).__name__ for layer in model.critic.q_networks[0]]
    assert layers[:4] == ["Linear", "Dropout", "LayerNorm", "SiLU"]  # DroQ's order, before the output Linear
    assert all(layer.p == 0.5 for layer in model.critic.modules() if isinstance(layer, th.nn.Dropout))
    observations = th.randn(64, 3)
    actions = th.zeros(64, 1)
    model.learn(30)  # train() puts the critic in training mode; the target network stays in eval mode
    model.policy.set_training_mode(True)
    assert model.critic.training and not model.critic_target.training
    assert not th.equal(model.critic(observations, actions)[0], model.critic(observations, actions)[0])
    assert th.equal(model.critic_target(observations, actions)[0], model.critic_target(observations, actions)[0])
    model.policy.set_training_mode(False)
    assert th.equal(model.critic(observations, actions)[0], model.critic(observations, actions)[0])
    model.save(tmp_path / "model")
    assert algorithm.load(tmp_path / "model").policy.critic_dropout == 0.5
    with pytest.raises(ValueError, match=r"critic_dropout must be in \[0, 1\) \(DroQ: 0.01\), got 1.0"):
        pendulum_model(algorithm, policy_kwargs=dict(critic_dropout=1.0))


def test_critic_dropout_needs_the_layer_norm_critics():
    with pytest.raises(ValueError, match="critic_dropout needs layer_norm=True"):
        pendulum_model(SiLRI, policy_kwargs=dict(critic_dropout=0.01, layer_norm=False))
