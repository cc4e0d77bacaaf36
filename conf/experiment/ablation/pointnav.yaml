# @package _global_
# SPEC Table II row "PointNav": R_pointnav only, no auxiliary heads (the PointNav baseline, SPEC §9).
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/pointnav init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: pointnav
  - override /aux: none

name: ablation_pointnav  # names the run dir and the row of falcon-report ablation
