# @package _global_
# PointNav with continuous velocity control (env.action=velocity, [sensors]): a tiny policy at 64x64 depth
# learns from scratch, in a few minutes on 2 CPU cores, to drive (v, omega) to goals 1-3 m away and to slow
# down inside the success radius (the velocity STOP rule: v < env.stop_speed there). At the end it is scored
# on human-free val episodes of the same distances beside a uniformly random policy. Lidar only:
# add env.sensors=[lidar].
defaults:
  - override /model: tiny
  - override /reward: pointnav

name: pointnav_velocity  # names the run dir
env:
  action: velocity  # (v, omega) commands through a TanhNormal head
  humans: false  # PointNav: an empty scene
  resolution: 64  # depth image side, pixels
  num_envs: 8  # sub-environments
  extra:
    sampler:  # short goals, so that learning shows within minutes (the paper's are 3-12 m)
      min_geodesic: 1.0  # m
      max_geodesic: 3.0  # m
trainer:
  total_frames: 163840  # env steps (about 3-4 minutes on an idle 2-core machine)
  rollout_length: 64  # steps per sub-env per update
  num_threads: 1  # torch threads: the renderer takes the other core
  validation:
    episodes: 48  # human-free val episodes, the same for the policy and the random one
    humans: false  # human-free, as training
    num_envs: 8  # sub-environments of the validation env
