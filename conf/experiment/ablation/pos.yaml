# @package _global_
# SPEC Table II row "+Pos": R_pointnav + the human-position head.
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/pos init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /env: socialnav
  - override /reward: pointnav
  - override /aux: position

name: ablation_pos  # names the run dir and the row of falcon-report ablation
