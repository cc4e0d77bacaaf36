# @package _global_
# Quickstart (the README's main job): a tiny policy learns PointNav in minutes on 2 CPU cores.
# No humans, R_pointnav only, a small dataset; at the end it scores the policy and a random one
# on human-free validation episodes and prints the table.
defaults:
  - override /model: tiny
  - override /reward: pointnav
  - override /aux: none

name: quickstart  # names the run dir (outputs/quickstart/seed0)
env:
  humans: false  # PointNav: no humans
  num_envs: 8  # sub-environments
  resolution: 64  # depth image side, pixels
  max_steps: 150  # steps before truncation
trainer:
  total_frames: 60000  # env steps of training
  rollout_length: 32  # steps per sub-env per update
  checkpoint_every: 25  # updates between checkpoints
  num_threads: 2  # torch threads (the whole 2-core machine)
  validation:
    episodes: 40  # human-free validation episodes for the policy and the random baseline
    num_envs: 8  # sub-environments of the validation env
    humans: false  # score on human-free episodes
