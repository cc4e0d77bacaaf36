# @package _global_
# SPEC Table II row "Falcon (all)": R_socialnav + all three SPM heads: the full method.
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/falcon init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: socialnav
  - override /aux: spm

name: ablation_falcon  # names the run dir and the row of falcon-report ablation
