# @package _global_
# A SPEC Table II row (its label below): R_pointnav + the human-count head.
# Fine-tunes a PointNav start as in the paper (SPEC §7): the shipped one by default, or your own:
#   falcon-train experiment=ablation/count init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /reward: pointnav
  - override /aux: count

init_from: pretrained:auto  # the shipped PointNav start of this model and env.resolution (the paper fine-tunes one, SPEC §7)
name: ablation_count  # names the run dir
label: "+Count"  # its row in falcon-report ablation (SPEC Table II)
table_row: 2  # the row's place in Table II
