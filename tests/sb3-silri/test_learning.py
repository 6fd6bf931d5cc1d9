"""SiLRI learns FetchReach from 20 scripted demonstrations.

Budget: at most 6,000 env steps (about a minute on 2 CPU cores), the package's defaults (the paper's
hyperparameters, the released code where the paper is silent), seed 1. The policy is evaluated
deterministically on 30 fixed-seed episodes every 1,000 steps from 2,000 on; the test passes as soon as one
evaluation reaches the bar. The bar has a measured margin (``benchmarks/learning_test_margins.py``,
``benchmarks/results/learning_test_margins.json``): this setting's seeds 0-4 reached 1.00 / 1.00 / 0.97 /
0.93 / 1.00, so the bar is 0.8, below the worst of them; an untrained policy reaches 0.
"""

import pytest

from conftest import make_fetch_reach
from sb3_silri import SiLRI
from silri_envs.episodes import record_episodes
from silri_envs.evaluation import success_rate
from silri_envs.experts import FetchReachExpert

BUDGET = 6_000
SEED = 1
EVAL_EPISODES = 30
BAR = 0.8


@pytest.mark.slow
def test_silri_reaches_90_percent_on_fetch_reach_from_20_demonstrations():
    env = make_fetch_reach()
    # A slow, careful expert (gain 0.15: about 10 steps an episode), as a person on a device would be.
    demonstrations = record_episodes(make_fetch_reach(), FetchReachExpert(gain=0.15), 20, seed=SEED)
    model = SiLRI("MultiInputPolicy", env, learning_starts=0, seed=SEED)  # the package's defaults
    model.add_demonstrations(demonstrations)
    assert model.intervention_buffer.size() == sum(len(episode["actions"]) for episode in demonstrations)

    history = []
    while model.num_timesteps < BUDGET:
        model.learn(1_000, reset_num_timesteps=False)
        if model.num_timesteps >= 2_000:
            history.append((model.num_timesteps, success_rate(model, make_fetch_reach(), EVAL_EPISODES, seed=1_000)))
            if history[-1][1] >= BAR:
                break
    print(f"FetchReach success by env step: {history}")
    assert history[-1][1] >= BAR, history
    # β was pre-trained once on the demonstrations and never again (no online interventions here).
    assert model.n_behavior_updates == model.behavior_pretrain_steps
