# @package _global_
# Stage 1 (SPEC §7): PointNav pretraining, no humans, R_pointnav only, no auxiliary heads.
# Writes outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt, which the SocialNav runs load
# with init_from=... (non-strict, fresh critic head by default).
defaults:
  - override /reward: pointnav

name: pointnav_pretrain  # names the run dir
env:
  humans: false  # PointNav: an empty scene
trainer:
  total_frames: 5000000  # env steps of pretraining
  validation:
    humans: false  # score on human-free validation episodes
