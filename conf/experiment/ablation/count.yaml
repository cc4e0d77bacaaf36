# @package _global_
# SPEC Table II row "+Count": R_pointnav + the human-count head.
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/count init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: pointnav
  - override /aux: count

name: ablation_count  # names the run dir and the row of falcon-report ablation
