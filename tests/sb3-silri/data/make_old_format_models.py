"""How hg_dagger_as_silri_subclass.zip and conrft_as_silri_subclass.zip were made, at commit 0ea9543, when HGDAgger and
ConRFT derived from SiLRI and saved β and λ; tests/sb3-silri/test_class_tree.py loads them with today's classes.

    cd tests && PYTHONPATH=. python sb3-silri/data/make_old_format_models.py sb3-silri/data   # at that commit
"""

import sys

import gymnasium as gym
import numpy as np
import torch as th

from conftest import ScheduledCopilot
from sb3_silri import ConRFT, HGDAgger
from silri_envs.wrappers import InterventionWrapper

output = sys.argv[1]
for algorithm, name in ((HGDAgger, "hg_dagger"), (ConRFT, "conrft")):
    copilot = ScheduledCopilot(set(range(0, 60, 3)), np.ones(1))
    env = InterventionWrapper(gym.make("Pendulum-v1", max_episode_steps=20), copilot)
    extra = dict(offline_steps=20) if algorithm is ConRFT else {}
    model = algorithm(
        "MlpPolicy",
        env,
        learning_starts=10,
        seed=0,
        buffer_size=1000,
        intervention_buffer_size=1000,
        policy_kwargs=dict(net_arch=[16, 16]),
        **extra,
    )
    model.learn(120)
    observations = th.linspace(-1, 1, 30).reshape(10, 3)
    print(name, model.actor(observations).detach().numpy().ravel()[:5], model.update_counts)
    model.save(f"{output}/{name}_as_silri_subclass.zip")
