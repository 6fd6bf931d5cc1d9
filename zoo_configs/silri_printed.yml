# SiLRI as the paper prints it (SILRI_PRESETS['printed']): ‖π − μβ‖² in Eq. (10)/(11), c = 0.1, plain ReLU MLPs, λ's
# output layer at zero, β batch 128, no actor pre-training, no clipping, targets once per learner step (Algorithm 1).
# The paper gives no update-to-data number: 2 critic steps per actor step, the released code's, as for every method.
# Equal compute in the grid: every method gets 2 critic steps and 1 actor step per env step (HG-DAgger: its 1 actor
# step), set here and recorded in each run's JSON.
# Every config of this package shares the paper's settings where the paper says the methods share them
# ("HIL-SERL, HG-Dagger and SiLRI share identical network architectures and hyperparameter settings"):
# [256, 256] networks, Adam 3e-4, γ 0.97, 128 online + 128 intervention transitions per batch, 20 initial
# demonstrations recorded from the same simulated human that then intervenes (unskilled, Intervention SOP).
# Observations are normalised (VecNormalize, running mean/std of the state keys): Fetch positions are
# ~1.3 m with differences of centimetres; without it SiLRI reached 10-23 % on FetchReach at 6k steps
# instead of 83 % (benchmarks/results/normalization.json). Evaluation envs run without a copilot (the
# launcher adds --eval-env-kwargs copilot_profile:None). Keys that are not SB3's go to the constructor.

default: &silri-printed-state
  policy: MultiInputPolicy
  n_timesteps: !!float 2e4
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 0
  batch_size: 128
  intervention_batch_size: 128
  intervention_buffer_size: 200000
  gamma: 0.97
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  tau: 0.005
  kappa: auto
  constraint_relaxation: 0.1
  constraint_distance: squared
  critic_updates_per_step: 2
  target_update: learner_step
  actor_pretrain_steps: 0
  max_grad_norm: null
  behavior_batch_size: 128
  behavior_pretrain_steps: 500
  behavior_update_interval: 50
  behavior_gradient_steps: 50
  exploration_noise_std: 0.05
  target_policy_noise: 0.05
  policy_kwargs: "dict(net_arch=[256, 256], lagrange_learning_rate=3e-6, behavior_learning_rate=3e-4, layer_norm=False, activation_fn=nn.ReLU, lagrange_output_init='zero')"
  # A copilot takes over: a run whose env never reports a takeover says so after 1,000 steps.
  expect_interventions: True
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback
    - silri_envs.callbacks.InitialDemonstrations:
        n_episodes: 20

silri/FetchReach-v0:
  <<: *silri-printed-state
  n_timesteps: !!float 1e4

silri/FetchPush-v0:
  <<: *silri-printed-state
  n_timesteps: !!float 2e5

silri/FetchPickAndPlace-v0:
  <<: *silri-printed-state
  n_timesteps: !!float 3e5

silri/FetchReachImage-v0: &silri-printed-state-image
  <<: *silri-printed-state
  n_timesteps: !!float 1e4
  buffer_size: 100000
  intervention_buffer_size: 50000
  normalize: "{'norm_obs': True, 'norm_reward': False, 'norm_obs_keys': ['observation', 'achieved_goal', 'desired_goal']}"
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
    image_size: 84

silri/FetchPushImage-v0:
  <<: *silri-printed-state-image
  n_timesteps: !!float 2e5

silri/FetchPickAndPlaceImage-v0:
  <<: *silri-printed-state-image
  n_timesteps: !!float 3e5

# Real arms (the actor-learner split: sb3-silri-distributed, or synchronous: sb3-silri-zoo train). 6-DoF pose
# increments + a discrete gripper head (κ = 6 continuous dims), 100 steps at 10 Hz, the person's SpaceMouse as
# copilot, and no VecNormalize (proprioception is already in metres and radians). hostname 127.0.0.1 is franky-sim;
# put your robot's address. Record the 20 initial demonstrations with the device first
# (python -m silri_envs.record) and pass the dataset as `demonstrations: <dataset id>`. Success comes from the
# person's success key (add `label_device: keyboard`: a two-button SpaceMouse has no button for it) or from
# `reward_classifier: <path>`, whose verdicts the same keys correct.
silri/Franka-v0: &silri-printed-state-arm
  <<: *silri-printed-state
  n_timesteps: !!float 2e4
  normalize: false
  policy_kwargs: "dict(net_arch=[256, 256], lagrange_learning_rate=3e-6, behavior_learning_rate=3e-4, discrete_gripper=True, layer_norm=False, activation_fn=nn.ReLU, lagrange_output_init='zero')"
  env_kwargs:
    hostname: 127.0.0.1
    copilot_device: spacemouse
    time_limit: 100
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback

silri/UR-v0:
  <<: *silri-printed-state-arm
  env_kwargs:
    hostname: 192.168.1.102
    control_mode: servo
    copilot_device: spacemouse
    time_limit: 100
