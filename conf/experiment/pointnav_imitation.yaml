# @package _global_
# PointNav by imitation (algorithm=dagger, falcon/trainer/imitation.py): DAgger from the A* oracle, a
# cheap start for the SocialNav stage (init_from=outputs/pointnav_imitation/seed0/checkpoints/policy_final.pt).
# Human-free, the paper's episodes (geodesic 3-12 m, up to 500 steps: the env's defaults); the loss is the
# cross-entropy on the expert's actions, the pointnav reward only logged. The expert acts with probability β,
# from 1 down to 0 over the first half of the frames (imitation.*), the learner's sampled action otherwise.
defaults:
  - override /model: tiny
  - override /reward: pointnav

name: pointnav_imitation  # names the run dir
algorithm: dagger  # imitation of the A* expert, not PPO
env:
  humans: false  # PointNav: an empty scene
  resolution: 64  # depth image side, pixels
trainer:
  total_frames: 1000000  # env steps of imitation
  rollout_length: 64  # steps per sub-env per update (1024 frames a batch)
  lr: 1.0e-3  # Adam learning rate: a supervised loss on a small network
  num_threads: 1  # torch threads: the depth renderer takes the other core
  validation:
    humans: false  # score on human-free validation episodes
