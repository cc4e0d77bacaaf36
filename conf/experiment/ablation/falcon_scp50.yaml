# @package _global_
# Beyond the paper: Falcon (R_socialnav + the three SPM heads) with the social-compliance penalties scaled x50, so
# that they weigh in R_socialnav. At the release's weights A*'s penalties sum to 0.24 % of its R_pointnav on
# social-proc-home/test (collision 0.010, proximity 0.018, trajectory 0.000 against 11.5 per episode, 100 episodes);
# x50 makes that about 12 %: large enough to shape the policy, small against the +10 success bonus and the -1.5 per
# metre progress term. Labelled as not the paper's in every table (RESULTS.md "The SCP terms").
defaults:
  - override /aux: spm

init_from: pretrained:auto  # the shipped PointNav start of this model and env.resolution (the paper fine-tunes one, SPEC §7)
name: ablation_falcon_scp50  # names the run dir
label: "Falcon, SCP x50 (not the paper's)"  # its row in falcon-report ablation
table_row: 9  # after Table II's seven rows and Proximity-Aware
reward:
  beta_human_collision: 0.75  # x50 the release's 0.015 (falcon/envs/transforms/reward_config.py)
  beta_proximity: 0.15  # x50 the release's 0.003
  beta_trajectory: 0.025  # x50 the release's 0.0005
