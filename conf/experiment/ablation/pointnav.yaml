# @package _global_
# A SPEC Table II row (its label below): R_pointnav only, no auxiliary heads (the PointNav baseline, SPEC §9).
# Fine-tune from the PointNav pretraining as in the paper (SPEC §7):
#   falcon-train experiment=ablation/pointnav init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /reward: pointnav

name: ablation_pointnav  # names the run dir
label: "PointNav"  # its row in falcon-report ablation (SPEC Table II)
table_row: 1  # the row's place in Table II
