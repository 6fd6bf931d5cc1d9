"""Can λ(s) become state-wise? Eq. (11) alone, on the states a trained SiLRI run's human visits.

The grid's trained SiLRI runs end with λ(s) ≈ 0 everywhere, also in the phases where the constraint is
violated (``constraint_by_phase.py``). This script isolates the multiplier: it takes the states the run's
own simulated human visits, with the slack ‖π − μβ‖² − κσ̄β − c that the trained π and β give there (held
fixed, as Eq. (11) holds them), and trains only the λ network on them, from

- ``trained``: the run's λ network and its Adam state, as the run left them (λ ≈ 0);
- ``reset``: the same network with its output layer zeroed, λ = ln 2 in every state (the start of a run),

each with the paper's λ learning rate and with ``--fast-learning-rate``. Reported every ``--log-every``
updates: mean λ over the states whose constraint is violated and over those where it holds.

    python benchmarks/lagrange_recovery.py benchmarks/results/grid/runs/silri__FetchPickAndPlace__skilled__seed0 \\
        --output benchmarks/results/lagrange_recovery.json
"""

import argparse
import copy
import json
import pathlib

import torch as th

from sb3_silri.analysis.constraint import visit_states
from sb3_silri.silri.losses import lagrange_loss


def train_multiplier(
    network: th.nn.Module,
    optimizer: th.optim.Optimizer,
    observations: dict[str, th.Tensor],
    distance: th.Tensor,
    behavior_std_mean: th.Tensor,
    kappa: float,
    relaxation: float,
    violated: th.Tensor,
    updates: int,
    batch_size: int,
    log_every: int,
    generator: th.Generator,
) -> list[dict[str, float]]:
    """
    Gradient steps of Eq. (11) on minibatches of fixed states, with π and β's quantities there held fixed.

    :param network: The λ network to train
    :param optimizer: Its optimizer
    :param observations: The states, normalised, stacked over states
    :param distance: ‖π(s) − μβ(s)‖² per state
    :param behavior_std_mean: σ̄β(s) per state
    :param kappa: κ of the run
    :param relaxation: c of the run
    :param violated: Whether each state's constraint is violated (positive slack), for the records
    :param updates: Gradient steps
    :param batch_size: States per step, drawn uniformly
    :param log_every: Steps between two records
    :param generator: Source of the minibatches
    :return: Every ``log_every`` updates: the update count, mean λ over violated and over satisfied states
    """
    history = []
    count = len(distance)
    for update in range(updates + 1):
        if update % log_every == 0:
            with th.no_grad():
                lagrange = network(observations).squeeze(1)
            history.append(
                {
                    "updates": update,
                    "lagrange_violated": float(lagrange[violated].mean()),
                    "lagrange_satisfied": float(lagrange[~violated].mean()),
                }
            )
        if update == updates:
            break
        batch = th.randint(count, (batch_size,), generator=generator)
        slack = distance[batch].unsqueeze(1) - kappa * behavior_std_mean[batch].unsqueeze(1) - relaxation
        loss = lagrange_loss(network({key: value[batch] for key, value in observations.items()}), slack)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return history


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="grid run folders of SiLRI")
    parser.add_argument("--episodes", type=int, default=20, help="episodes the run's human drives")
    parser.add_argument("--updates", type=int, default=20_000, help="λ updates per variant (a grid run makes 20,000)")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--fast-learning-rate", type=float, default=3e-4)
    parser.add_argument("--log-every", type=int, default=2_000)
    parser.add_argument("--seed", type=int, default=90_000)
    parser.add_argument("--output", type=pathlib.Path, default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    results = {}
    for run in args.runs:
        visited = visit_states(run, args.episodes, args.seed)
        observations = {key: th.as_tensor(value) for key, value in visited.observations.items()}
        distance = th.as_tensor(visited.distance, dtype=th.float32)
        behavior_std_mean = th.as_tensor(visited.behavior_std_mean, dtype=th.float32)
        constraint = (visited.model.constraint.kappa, visited.model.constraint.relaxation)
        violated = th.as_tensor(visited.slack > 0)
        violated_fraction = float((visited.slack > 0).mean())
        trained = visited.model.policy.lagrange
        paper_learning_rate = trained.optimizer.param_groups[0]["lr"]
        results[run.name] = {"states": len(distance), "violated_fraction": violated_fraction, "variants": {}}
        print(f"{run.name}: {len(distance)} states, {violated_fraction:.0%} violated")
        for start in ("trained", "reset"):
            for learning_rate in (paper_learning_rate, args.fast_learning_rate):
                network = copy.deepcopy(trained)
                optimizer = th.optim.Adam(network.parameters(), lr=learning_rate)
                if start == "trained":
                    optimizer.load_state_dict(trained.optimizer.state_dict())
                    optimizer.param_groups[0]["lr"] = learning_rate
                else:
                    th.nn.init.zeros_(network.output.weight)
                    th.nn.init.zeros_(network.output.bias)
                generator = th.Generator().manual_seed(args.seed)
                history = train_multiplier(
                    network,
                    optimizer,
                    observations,
                    distance,
                    behavior_std_mean,
                    *constraint,
                    violated,
                    args.updates,
                    args.batch_size,
                    args.log_every,
                    generator,
                )
                name = f"{start}, lr {learning_rate:g}"
                results[run.name]["variants"][name] = history
                trace = "  ".join(f"{row['lagrange_violated']:.3f}/{row['lagrange_satisfied']:.3f}" for row in history)
                print(f"  {name:>20}, λ violated/satisfied every {args.log_every} updates: {trace}")
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
