"""End to end on FetchPush: 20 unskilled demonstrations, SiLRI, SOP-gated unskilled interventions.

Budget: 20,000 env steps (about twelve minutes on 2 CPU cores), the shipped ``zoo_configs/silri.yml`` entry,
seed 0: the run of ``benchmarks/hil_push.py``. With the released-code defaults
(``benchmarks/results/learning_test_margins.json``) the policy fitted to the demonstrations alone succeeds in
0.03 of 30 fixed copilot-free episodes, after 5k/10k/15k/20k steps of human-in-the-loop training in
0.10/0.13/0.13/0.20, and the last 100 training episodes without any human step succeed in 0.36 (the earlier
printed-style defaults: 0.03/0.10/0.13/0.17 and 0.22, ``benchmarks/results/hil_push.json``). Passes when the last
100 training episodes succeed without the human at least 0.10 above the demonstrations-alone policy (measured
margin 0.23 over that), and the final copilot-free success is above it too.
"""

import numpy as np
import pytest

from sb3_silri.analysis import hil_push

BUDGET = 20_000
MARGIN = 0.10


# 20,000 env steps take about 12 minutes on two idle cores and passed the suite's 900 s limit when the cores were
# shared (measured 2026-12-16): this one test gets twice the limit.
@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_interventions_lift_autonomous_success_above_the_demonstrations_alone():
    result = hil_push.run("FetchPush", budget=BUDGET, eval_every=5_000, eval_episodes=30, seed=0)
    alone = result["demonstrations_alone"]
    final = result["history"][-1]["copilot_free_success"]
    late = np.mean([episode["autonomous_success"] for episode in result["episodes"][-100:]])
    print(f"demonstrations alone {alone:.2f}; last 100 episodes {late:.2f}; history {result['history']}")
    assert result["history"][-1]["env_steps"] >= BUDGET
    assert late >= alone + MARGIN, (alone, late)
    assert final > alone, result["history"]
    # The human did intervene online: D_I holds more than the demonstrations.
    assert result["history"][-1]["intervention_buffer"] > result["demonstration_steps"]
