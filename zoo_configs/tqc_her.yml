# TQC (sb3-contrib) with HER and rl-baselines3-zoo's published hyperparameters for FetchReach/FetchPush
# (rl_zoo3 2.9 hyperparams/tqc.yml), on our tasks without any human: no copilot, no demonstrations, Fetch's own
# -1/0 reward (HER relabels goals with it; our +10/-0.05 reward ends the episode, which HER cannot relabel).
# The pure-RL reference a user would pick today. Run with --algo tqc.

silri/FetchReach-v0:
  n_timesteps: !!float 2e4
  policy: MultiInputPolicy
  buffer_size: 1000000
  ent_coef: auto
  batch_size: 256
  gamma: 0.95
  learning_rate: 0.001
  learning_starts: 1000
  normalize: True
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
  policy_kwargs: "dict(net_arch=[64, 64], n_critics=1)"
  env_kwargs:
    copilot_profile: null
    reward_mode: env
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback

silri/FetchPush-v0: &her-push
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  buffer_size: 1000000
  batch_size: 2048
  gamma: 0.95
  learning_rate: !!float 1e-3
  tau: 0.05
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
  policy_kwargs: "dict(net_arch=[512, 512, 512], n_critics=2)"
  env_kwargs:
    copilot_profile: null
    reward_mode: env
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback

silri/FetchPickAndPlace-v0:
  <<: *her-push
