# @package _global_
# SPEC Table II row "+Traj": R_pointnav + the future-trajectory head.
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/traj init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: pointnav
  - override /aux: trajectory

name: ablation_traj  # names the run dir and the row of falcon-report ablation
