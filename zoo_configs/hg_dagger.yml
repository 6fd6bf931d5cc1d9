# HG-DAgger: behavior cloning of the actor on D_I (demonstrations and takeovers) only; no critic, β or λ.
# Equal compute in the grid: every method gets 2 critic steps and 1 actor step per env step (HG-DAgger: its 1 actor
# step), the same Linear → LayerNorm → SiLU networks and gradient clipping at norm 40 as SiLRI as released; set here
# and recorded in each run's JSON.
# Every config of this package shares the paper's settings where the paper says the methods share them
# ("HIL-SERL, HG-Dagger and SiLRI share identical network architectures and hyperparameter settings"):
# [256, 256] networks, Adam 3e-4, γ 0.97, 128 online + 128 intervention transitions per batch, 20 initial
# demonstrations recorded from the same simulated human that then intervenes (unskilled, Intervention SOP).
# Observations are normalised (VecNormalize, running mean/std of the state keys): Fetch positions are
# ~1.3 m with differences of centimetres; without it SiLRI reached 10-23 % on FetchReach at 6k steps
# instead of 83 % (benchmarks/results/normalization.json). Evaluation envs run without a copilot (the
# launcher adds --eval-env-kwargs copilot_profile:None). Keys that are not SB3's go to the constructor.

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
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  exploration_noise_std: 0.0
  max_grad_norm: 40.0
  policy_kwargs: "dict(net_arch=[256, 256], layer_norm=True, activation_fn=nn.SiLU)"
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
  normalize: "{'norm_obs': True, 'norm_reward': False, 'norm_obs_keys': ['observation', 'achieved_goal', 'desired_goal']}"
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

# gym-hil's PandaPickCube as silri_envs builds it (pip install "sb3-silri[gym-hil]"): state observations, 100 steps at
# 10 Hz; the gripper is gym-hil's close / stay / open, learned by the discrete head as SiLRI's (gripper_commands).
silri/PandaPickCube-v0:
  <<: *hg-dagger-state
  n_timesteps: !!float 2e4
  policy_kwargs: "dict(net_arch=[256, 256], layer_norm=True, activation_fn=nn.SiLU, discrete_gripper=True, gripper_commands=(-1.0, 0.0, 1.0))"
