# @package _global_
# SPEC Table II row "+SCP": R_socialnav (social-compliance penalties on), no auxiliary heads.
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/scp init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: socialnav
  - override /aux: none

name: ablation_scp  # names the run dir and the row of falcon-report ablation
