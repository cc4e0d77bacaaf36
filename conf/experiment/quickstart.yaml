# @package _global_
# Quickstart (the README's main job): a tiny policy learns PointNav in minutes on 2 CPU cores.
# No humans, R_pointnav only, short episodes of the built-in dataset; at the end it scores the
# policy and a uniformly random one on human-free validation episodes and prints the table.
# Measured: 1 min 44 s on 2 idle cores; success 50% vs 0% for the random policy (2026-12-17; with trainer.policy_lag=1: 1 min 24 s, 65%; 40 episodes, one seed each).
defaults:
  - override /model: tiny
  - override /reward: pointnav

name: quickstart  # names the run (its folder: outputs/quickstart/<date_time>)
env:
  humans: false  # PointNav: no humans
  num_envs: 8  # sub-environments
  resolution: 64  # depth image side, pixels
  max_steps: 100  # steps before truncation (the goals are near)
  extra:  # dataset options (falcon/sim/episodes/datasets.py DatasetOptions); also used for the validation split
    sampler:  # episode sampler options (falcon/sim/episodes/episode_sampler.py EpisodeSamplerConfig)
      min_geodesic: 1.5  # metres, nearest goal (the paper's episodes: 3 m and more)
      max_geodesic: 4.0  # metres, farthest goal
trainer:
  total_frames: 60000  # env steps of training
  rollout_length: 32  # steps per sub-env per update
  lr: 1.0e-3  # Adam learning rate, above the paper's 2.5e-4: a tiny network, few updates
  checkpoint_every: 25  # updates between checkpoints
  num_threads: 1  # torch threads: with the depth renderer's threads, 2 torch threads ran 6x slower on 2 cores
  validation:
    episodes: 40  # human-free validation episodes for the policy and the random baseline
    num_envs: 8  # sub-environments of the validation env
    humans: false  # score on human-free episodes
hydra:
  run:
    dir: outputs/quickstart/${now:%Y-%m-%d_%H-%M-%S}  # a fresh folder per run, so the README command can be run again
