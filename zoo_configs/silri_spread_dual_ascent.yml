# Issue 15's third variant: the paper's distance ‖π − μβ‖² against β's own q-spread, the q-quantile of ‖a − μβ(s)‖²
# for a ~ β(·|s) (constraint_distance: spread), with λ(s) by per-state dual ascent as in
# silri_standardized_dual_ascent.yml. Why: with the standardized distance the actor's imitation weight is λ·σβ⁻², so
# the human's consistency acted through σβ⁻² (3.5–5.9× higher where he is consistent) and λ itself stayed
# nearly flat (1.8× higher where violated). Keeping the distance in action units makes λ(s) the imitation weight and
# puts the consistency into the bound. Everything else is silri.yml (SiLRI as released). Declared in docs/results.md
# before its runs.
default: &silri-spread-dual-state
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
  constraint_distance: spread
  constraint_quantile: 0.9
  lagrange_update: dual_ascent
  lagrange_step_size: 0.01
  lagrange_floor: 0.001
  lagrange_ceiling: 10.0
  critic_updates_per_step: 2
  target_update: critic_step
  actor_pretrain_steps: 500
  max_grad_norm: 40.0
  behavior_batch_size: 256
  behavior_pretrain_steps: 500
  behavior_update_interval: 50
  behavior_gradient_steps: 50
  exploration_noise_std: 0.05
  target_policy_noise: 0.05
  policy_kwargs: "dict(net_arch=[256, 256], lagrange_learning_rate=3e-4, behavior_learning_rate=3e-4, layer_norm=True, activation_fn=nn.SiLU, lagrange_output_init='orthogonal')"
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
  <<: *silri-spread-dual-state
  n_timesteps: !!float 1e4

silri/FetchPush-v0:
  <<: *silri-spread-dual-state
  n_timesteps: !!float 2e5

silri/FetchPickAndPlace-v0:
  <<: *silri-spread-dual-state
  n_timesteps: !!float 3e5

silri/FetchReachImage-v0: &silri-spread-dual-state-image
  <<: *silri-spread-dual-state
  n_timesteps: !!float 1e4
  buffer_size: 100000
  intervention_buffer_size: 50000
  normalize: "{'norm_obs': True, 'norm_reward': False, 'norm_obs_keys': ['observation', 'achieved_goal', 'desired_goal']}"
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
    image_size: 84

silri/FetchPushImage-v0:
  <<: *silri-spread-dual-state-image
  n_timesteps: !!float 2e5

silri/FetchPickAndPlaceImage-v0:
  <<: *silri-spread-dual-state-image
  n_timesteps: !!float 3e5

# Real arms (the actor-learner split: sb3-silri-distributed, or synchronous: sb3-silri-zoo train). 6-DoF pose
# increments + a discrete gripper head (κ = 6 continuous dims), 100 steps at 10 Hz, the person's SpaceMouse as
# copilot, and no VecNormalize (proprioception is already in metres and radians). hostname 127.0.0.1 is franky-sim;
# put your robot's address. Record the 20 initial demonstrations with the device first
# (python -m silri_envs.record) and pass the dataset as `demonstrations: <dataset id>`. Success comes from the
# person's success key (add `label_device: keyboard`: a two-button SpaceMouse has no button for it) or from
# `reward_classifier: <path>`, whose verdicts the same keys correct.
silri/Franka-v0: &silri-spread-dual-state-arm
  <<: *silri-spread-dual-state
  n_timesteps: !!float 2e4
  normalize: false
  policy_kwargs: "dict(net_arch=[256, 256], lagrange_learning_rate=3e-4, behavior_learning_rate=3e-4, discrete_gripper=True, layer_norm=True, activation_fn=nn.SiLU, lagrange_output_init='orthogonal')"
  env_kwargs:
    hostname: 127.0.0.1
    copilot_device: spacemouse
    time_limit: 100
  callback:
    - sb3_silri.common.callbacks.HILMetricsCallback

silri/UR-v0:
  <<: *silri-spread-dual-state-arm
  env_kwargs:
    hostname: 192.168.1.102
    control_mode: servo
    copilot_device: spacemouse
    time_limit: 100

# gym-hil's PandaPickCube (LeRobot's simulation; pip install "sb3-silri[gym-hil]"), state observations, 100 steps at
# 10 Hz; the gripper is gym-hil's [0, 2] close / stay / open, learned by the discrete head (gripper_commands).
# gym_hil/PandaPickCube-v0 is gym-hil's own id: this package's simulated human (PandaPickCubeExpert, unskilled,
# Intervention SOP) takes over through env_wrapper, gym-hil's 1 s pause at every reset is off. A person on
# gym-hil's gamepad or keyboard instead: use gym_hil/PandaPickCubeGamepad-v0 / -Keyboard-v0 and drop env_wrapper;
# its takeovers arrive as is_intervention / teleop_action. silri/PandaPickCube-v0 is the same task built by
# silri_envs (copilot_profile in env_kwargs, copilot-free evaluation as for the Fetch tasks).
gym_hil/PandaPickCube-v0:
  <<: *silri-spread-dual-state
  n_timesteps: !!float 2e4
  policy_kwargs: "dict(net_arch=[256, 256], lagrange_learning_rate=3e-4, behavior_learning_rate=3e-4, layer_norm=True, activation_fn=nn.SiLU, lagrange_output_init='orthogonal', discrete_gripper=True, gripper_commands=(-1.0, 0.0, 1.0))"
  env_kwargs:
    reset_delay_seconds: 0.0
  env_wrapper:
    - silri_envs.gym_hil_tasks.wrap_gym_hil:
        copilot_profile: unskilled
        gating: sop

silri/PandaPickCube-v0:
  <<: *silri-spread-dual-state
  n_timesteps: !!float 2e4
  policy_kwargs: "dict(net_arch=[256, 256], lagrange_learning_rate=3e-4, behavior_learning_rate=3e-4, layer_norm=True, activation_fn=nn.SiLU, lagrange_output_init='orthogonal', discrete_gripper=True, gripper_commands=(-1.0, 0.0, 1.0))"
  env_kwargs:
    copilot_profile: unskilled
    gating: sop
