# @package _global_
# Quickstart (the README's main job): the paper's task in minutes on 2 CPU cores. The shipped PointNav
# start (falcon/pretrained/tiny-64-v2) is fine-tuned among walking humans with the SCP reward and the three
# SPM heads (Falcon, SPEC Table II's last row); at the end the fine-tuned policy, the start it began from
# and A* are scored on the same test episodes with humans, and the table is printed.
defaults:
  - override /model: tiny
  - override /aux: spm

name: quickstart  # names the run (its folder: outputs/quickstart/<date_time>)
init_from: pretrained:auto  # the shipped start of this model and resolution (tiny at 64x64)
env:
  num_envs: 8  # sub-environments
  resolution: 64  # depth image side, pixels (the start's)
trainer:
  total_frames: 40960  # env steps of fine-tuning
  rollout_length: 64  # steps per sub-env per update
  num_threads: 1  # torch threads: with the depth renderer's threads, 2 torch threads ran 6x slower on 2 cores
  checkpoint_every: 20  # updates between checkpoints
  validation:
    episodes: 40  # test episodes with humans, the same for the three rows
    split: test  # the held-out split (a few minutes; the paper's tables use all of it)
    num_envs: 8  # sub-environments of the validation env
    random_baseline: false  # the start and A* are the comparisons that matter here
    baselines: [start, astar]  # the policy the run began from, and the oracle planner
hydra:
  run:
    dir: outputs/quickstart/${now:%Y-%m-%d_%H-%M-%S}  # a fresh folder per run, so the README command can be run again
