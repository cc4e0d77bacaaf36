# @package _global_
# SPEC Table II row "Count+Pos+Traj": R_pointnav + all three SPM heads.
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/spm init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: pointnav
  - override /aux: spm

name: ablation_spm  # names the run dir and the row of falcon-report ablation
