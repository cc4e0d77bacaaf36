# @package _global_
# A SPEC Table II row (its label below): R_socialnav (social-compliance penalties on), no auxiliary heads.
# Fine-tunes a PointNav start as in the paper (SPEC §7): the shipped one by default, or your own:
#   falcon-train experiment=ablation/scp init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
# The env, reward (R_socialnav) and heads (none) are config.yaml's defaults.

init_from: pretrained:auto  # the shipped PointNav start of this model and env.resolution (the paper fine-tunes one, SPEC §7)
name: ablation_scp  # names the run dir
label: "+SCP"  # its row in falcon-report ablation (SPEC Table II)
table_row: 5  # the row's place in Table II
