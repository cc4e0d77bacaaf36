name: ablation_falcon_scp50
label: Falcon, SCP x50 (not the paper's)
table_row: 9
seed: 3
algorithm: ppo
resume: true
resume_allow_changes: []
init_from: pretrained:auto
reset_critic: true
env:
  num_envs: 16
  resolution: 64
  max_steps: 500
  dt: 0.25
  success_distance: 0.2
  humans: true
  max_humans: 6
  future_horizon: 5
  end_on_human_collision: true
  humans_avoid_robot: false
  episode_order: random
  psc_distance: 1.0
  renderer_threads: 1
  render_terminal: false
  renderer_backend: auto
  episode_cache_mib: 1024.0
  dataset: social-proc-home
  split: train
  scenes_dir: null
  data_dir: null
  env_reward: zero
  pointnav_progress: 1.5
  pointnav_slack: 0.002
  pointnav_success: 10.0
  extra: {}
  max_episodes: null
reward:
  beta_distance: 1.5
  slack: 0.002
  beta_success: 10.0
  beta_static_collision: 0.005
  beta_human_collision: 0.75
  beta_proximity: 0.15
  proximity_radius: 2.0
  proximity_sigma: 2.0
  beta_trajectory: 0.025
  trajectory_threshold: 0.05
  goal_cancel_distance: 2.0
model:
  variant: tiny
  overrides: {}
  precision: fp32
  small_map_convs: true
  channels_last_pool: true
aux:
  heads:
  - count
  - position
  - trajectory
  beta_aux: 0.1
  hidden_size: 128
  num_heads: 4
  num_sectors: 8
  loss_kwargs: {}
  group_by_length: true
  packed_episodes: true
  fused_attention: true
trainer:
  total_frames: 512000
  rollout_length: 128
  ppo_epochs: 2
  num_minibatches: 2
  lr: 0.00025
  lr_decay: none
  adam_eps: 1.0e-05
  fused_adam: true
  max_grad_norm: 0.2
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2
  critic_coeff: 0.5
  entropy_coeff: 0.01
  beta_main: 1.0
  normalize_advantage: false
  value_loss: clipped_mse
  critic_warmup_updates: 0
  checkpoint_every: 50
  policy_lag: 0
  keep_full_checkpoints: 2
  device: cpu
  num_threads: 1
  reuse_freed_memory: false
  free_memory_slack_mib: 64.0
  validation:
    episodes: 0
    split: val
    num_envs: 4
    humans: null
    deterministic: false
    random_baseline: true
    baselines: []
imitation:
  beta_start: 1.0
  beta_end: 0.0
  beta_decay_share: 0.5
collector:
  backend: local
  num_workers: 1
  worker_threads: 1
  ray_address: null
  ray_num_cpus: null
  cpus_per_worker: 1.0
  max_worker_restarts: 3
logger:
  backend: csv
  log_every: 1
  progress_bar: true
  project: falcon
viz:
  name: none
  options: {}
export:
  dir: results/table2/${name}/seed${seed}
  evaluate:
  - social-proc-home/test
  - social-proc-hall/test
  seed: 0
  num_envs: 8
  curve_split: val
  curve_episodes: 50
  max_policy_mib: 2.0
  env: {}
