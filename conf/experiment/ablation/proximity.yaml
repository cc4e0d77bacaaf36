# @package _global_
# SPEC Table II row "Proximity-Aware": R_pointnav + risk and social-compass heads (Cancelli et al. 2023, SPEC §9).
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/proximity init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: pointnav
  - override /aux: proximity

name: ablation_proximity  # names the run dir and the row of falcon-report ablation
