# The pure-RL reference at the size of the human-in-the-loop methods: TQC (sb3-contrib) + HER, no human, no
# demonstrations, Fetch's own -1/0 reward (HER relabels goals with it), with the HIL methods' [256, 256] networks,
# a batch of 256 (their 128 + 128) and one gradient step per env step, so that it runs at the grid's 20,000-step
# budget on a CPU core. rl-zoo's published configuration (3×512, batch 2,048) stays in tqc_her.yml for machines
# with a GPU. Everything else is rl-zoo's FetchPush entry (γ 0.95, lr 1e-3, τ 0.05, 'future' goals × 4, 2 critics).
# Run with --algo tqc_small.

silri/FetchReach-v0: &her-small
  n_timesteps: !!float 2e4
  policy: MultiInputPolicy
  buffer_size: 1000000
  batch_size: 256
  gamma: 0.95
  learning_rate: !!float 1e-3
  tau: 0.05
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  normalize: True
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"
  policy_kwargs: "dict(net_arch=[256, 256], n_critics=2)"
  env_kwargs:
    copilot_profile: null
    reward_mode: env
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback

silri/FetchPush-v0:
  <<: *her-small

silri/FetchPickAndPlace-v0:
  <<: *her-small
