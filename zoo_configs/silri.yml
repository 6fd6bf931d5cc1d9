# SiLRI hyperparameters in rl-zoo format, keyed by env id: the paper's Table "Training Details"
# (batch 128 online + 128 intervention, Adam 3e-4 for actor, critic and β, 3e-6 for λ, γ 0.97, κ = number
# of continuous action dims, c = 0.1) with the simulated unskilled human gated by the Intervention SOP.
# Keys that are not SB3's (intervention_batch_size, kappa, ...) go to the SiLRI constructor unchanged.
# Evaluation envs run without a copilot: the launcher adds --eval-env-kwargs copilot_profile:None.

default: &silri-state
  policy: MultiInputPolicy
  n_timesteps: !!float 2e4
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 0
  batch_size: 128
  intervention_batch_size: 128
  intervention_buffer_size: 200000
  gamma: 0.97
  tau: 0.005
  kappa: auto
  constraint_relaxation: 0.1
  behavior_pretrain_steps: 500
  behavior_update_interval: 50
  behavior_gradient_steps: 50
  exploration_noise_std: 0.05
  target_policy_noise: 0.05
  policy_kwargs: "dict(net_arch=[256, 256], lagrange_learning_rate=3e-6, behavior_learning_rate=3e-4)"
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback

silri/FetchReach-v0:
  <<: *silri-state
  n_timesteps: !!float 1e4

silri/FetchPush-v0:
  <<: *silri-state
  n_timesteps: !!float 2e5

silri/FetchPickAndPlace-v0:
  <<: *silri-state
  n_timesteps: !!float 3e5

silri/FetchReachImage-v0: &silri-image
  <<: *silri-state
  n_timesteps: !!float 1e4
  buffer_size: 100000
  intervention_buffer_size: 50000
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
    image_size: 84

silri/FetchPushImage-v0:
  <<: *silri-image
  n_timesteps: !!float 2e5

silri/FetchPickAndPlaceImage-v0:
  <<: *silri-image
  n_timesteps: !!float 3e5
