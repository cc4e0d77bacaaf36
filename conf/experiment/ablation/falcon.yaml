# @package _global_
# A SPEC Table II row (its label below): R_socialnav + all three SPM heads: the full method.
# Fine-tunes a PointNav start as in the paper (SPEC §7): the shipped one by default, or your own:
#   falcon-train experiment=ablation/falcon init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
defaults:
  - override /aux: spm

init_from: pretrained:auto  # the shipped PointNav start of this model and env.resolution (the paper fine-tunes one, SPEC §7)
name: ablation_falcon  # names the run dir
label: "Falcon (all)"  # its row in falcon-report ablation (SPEC Table II)
table_row: 7  # the row's place in Table II
