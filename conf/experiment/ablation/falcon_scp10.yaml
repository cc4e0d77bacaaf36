# @package _global_
# Beyond the paper: Falcon (R_socialnav + the three SPM heads) with the social-compliance penalties scaled x10, so
# that they weigh in R_socialnav (at the release's weights they sum to a fraction of a percent of R_pointnav for A*
# and the trained policies: RESULTS.md "The SCP terms"). Labelled as not the paper's in every table.
defaults:
  - override /aux: spm

init_from: pretrained:auto  # the shipped PointNav start of this model and env.resolution (the paper fine-tunes one, SPEC §7)
name: ablation_falcon_scp10  # names the run dir
label: "Falcon, SCP x10 (not the paper's)"  # its row in falcon-report ablation
table_row: 9  # after Table II's seven rows and Proximity-Aware
reward:
  beta_human_collision: 0.15  # x10 the release's 0.015 (falcon/envs/transforms/reward_config.py)
  beta_proximity: 0.03  # x10 the release's 0.003
  beta_trajectory: 0.005  # x10 the release's 0.0005
