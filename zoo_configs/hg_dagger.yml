# HG-DAgger in rl-zoo format: SiLRI's networks, buffers and shared hyperparameters (the paper: "HIL-SERL,
# HG-Dagger and SiLRI share identical network architectures and hyperparameter settings"); only the
# actor learns, by behavior cloning on D_I (demonstrations and the copilot's takeovers).

default: &hg-dagger-state
  policy: MultiInputPolicy
  n_timesteps: !!float 2e4
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 0
  batch_size: 128
  intervention_batch_size: 128
  intervention_buffer_size: 200000
  gamma: 0.97
  exploration_noise_std: 0.0
  policy_kwargs: "dict(net_arch=[256, 256])"
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback

silri/FetchReach-v0:
  <<: *hg-dagger-state
  n_timesteps: !!float 1e4

silri/FetchPush-v0:
  <<: *hg-dagger-state
  n_timesteps: !!float 2e5

silri/FetchPickAndPlace-v0:
  <<: *hg-dagger-state
  n_timesteps: !!float 3e5

silri/FetchReachImage-v0: &hg-dagger-image
  <<: *hg-dagger-state
  n_timesteps: !!float 1e4
  buffer_size: 100000
  intervention_buffer_size: 50000
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
    image_size: 84

silri/FetchPushImage-v0:
  <<: *hg-dagger-image
  n_timesteps: !!float 2e5

silri/FetchPickAndPlaceImage-v0:
  <<: *hg-dagger-image
  n_timesteps: !!float 3e5
