agent:
  boundary_max:
  - 1.0
  - 1.0
  boundary_min:
  - -1.0
  - -1.0
  ddpg:
    act_noise: 0.1
  gamma: 1.0
  hidden_sizes:
  - 256
  - 256
  - 256
  learning_rate: 0.001
  polyak: 0.995
  sac:
    alpha: 0.1
  td3:
    act_noise: 0.1
    noise_clip: 0.5
    policy_delay: 2
    target_noise: 0.2
  type: sac
buffer:
  her:
    goal_selection_strategy: final
    n_sampled_goal: 4
    state_check: true
  hier:
    buffer_size: 1e6
    include_test: true
    include_train: true
    lambda:
      ama:
        lambda_end: -10
        lambda_margin: 10
        lambda_start: -50
        window: 20
      amar:
        lambda_end: -10
        lambda_margin_relative: 0.1
        lambda_start: -50
        window: 20
      fix:
        lambda: -20
      mode: predefined
      multifix:
        batch_bin_min_sample: 10
        lambdas:
        - -10
        - -20
        - -30
        - -40
        xis:
        - 0.125
        - 0.125
        - 0.125
        - 0.125
      predefined:
        lambda_end: -10
        lambda_profile: linear
        lambda_saturation_t: 0.8
        lambda_start: -100
    success_cond: false
    xi:
      mode: fix
      prioritized:
        alpha: 0.95
        xi_max: 0.9
        xi_min: 0.1
      set_prioritized_for_PER: false
      xi: 0.5
  per:
    alpha: 0.6
    beta_frames_ratio: 0.8
    beta_start: 0.4
    mode: noper
  replay_buffer_size: 1e6
environment:
  act_dim: 2
  camera: false
  headless: true
  name: gymmaze
  obs_dim: 6
  reward:
    reward_bonus: 0
    reward_scalor: 1
    reward_shaping_type: sparse
  task:
    name: PointMaze_UMaze-v3
    params:
      gymmaze:
        continuing_task: false
        maze_map:
        - - 1
          - 1
          - 1
          - 1
          - 1
          - 1
          - 1
        - - 1
          - r
          - 1
          - 0
          - 0
          - g
          - 1
        - - 1
          - r
          - 1
          - 0
          - 1
          - g
          - 1
        - - 1
          - r
          - 1
          - 0
          - 1
          - g
          - 1
        - - 1
          - r
          - 1
          - 0
          - 1
          - g
          - 1
        - - 1
          - r
          - 0
          - 0
          - 1
          - g
          - 1
        - - 1
          - 1
          - 1
          - 1
          - 1
          - 1
          - 1
eval:
  freq: 10000.0
  num_episodes: 100
general:
  current_dir: .
  demodir: demos
  exp_name: authors_PointMaze-S_sac_hier_her_r4
  init_weights:
    bool: false
    mode: all
    path: logs/0928_X_PandaPush-v3_sac_controldiscrete_const/0/model_backup/model_best_model
  logdir: logs
  seed: 410
hardware:
  cpu_max:
  - 1
  cpu_min:
  - 0
  gpu:
  - 0
logger:
  model:
    save:
      best_start_t: 0.0
      freq: 20
      measure: reward
      mode: pi
  rollout:
    stats_window_size: 10
  state_change:
    stats_window_size: 100
  train:
    stats_window_size: 1
sampler:
  max_ep_len: 500
  start_steps: 1000
trainer:
  batch_size: 256
  init_state:
    ise:
      balancediscard_ratio: 0.8
      control:
        step: 0.01
        target_value: 0.8
        window_size: 20
      controladaptive:
        Delta: 0.2
        step: 0.01
        target_max: 0.9
        window_size_eval: 3
        window_size_rollout: 20
      predefined:
        profile: linear
        saturation_t: 0.8
      predefined2stage:
        change_stage: 0.5
        profile: linear
        stage1:
          saturation_t: 0.4
        stage2:
          saturation_t: 0.8
      predefined3stage:
        change_stage12: 0.3
        change_stage23: 0.6
        profile: linear
        stage1:
          saturation_t: 0.2
        stage2:
          saturation_t: 0.5
        stage3:
          saturation_t: 0.8
      range_growth_mode: simple
      ratio_discard_lag: 0.1
      selfpaced:
        lower_cond: 0.2
        step: 0.05
        upper_cond: 0.8
        window_size: 20
    isedisc:
      g:
      - - 1
        - 3
      predefined:
        profile: linear
        saturation_t: 0.8
      r:
      - - 1
        - 1
    type: max
  total_timesteps: 500000.0
  update_after: 1e2
  update_every: 50
