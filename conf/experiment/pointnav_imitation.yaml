# @package _global_
# PointNav by imitation (algorithm=dagger, falcon/trainer/imitation.py): DAgger from the A* oracle, the
# cheap start the SocialNav runs fine-tune (falcon/pretrained/tiny-64-v2 is this run's final policy: 38.0 min of
# training on the 2-core machine; RESULTS.md "PointNav starts"). Human-free, the paper's episodes (geodesic 3-12 m,
# up to 500 steps: the env's defaults); the loss is the cross-entropy on the expert's actions, the pointnav
# reward only logged. The expert acts with probability β, from 1 down to 0 over the first 307 k frames
# (imitation.*), the learner's sampled action otherwise; the expert STOPs 7 cm inside the success distance; the
# learning rate decays linearly to 0. The next batch is collected (env, learner copy and expert in one worker
# process) while the learner updates on this one.
defaults:
  - override /model: tiny
  - override /reward: pointnav

name: pointnav_imitation  # names the run dir
algorithm: dagger  # imitation of the A* expert, not PPO
imitation:
  beta_decay_share: 0.1667  # β reaches 0 after 307 k frames: the rest is on the learner's own states
  expert_stop_margin: 0.07  # m: STOP labels below 0.13 m (val success 94.0 % with it, 89.0 % without; RESULTS.md)
env:
  humans: false  # PointNav: an empty scene
  resolution: 64  # depth image side, pixels
trainer:
  total_frames: 1843200  # env steps of imitation (38 min on the 2-core machine, about 800 frames/s)
  policy_lag: 1  # collect batch k+1 during update k (BENCHMARKS.md "DAgger training throughput"; 0: one after the other)
  rollout_length: 64  # steps per sub-env per update (1024 frames a batch)
  ppo_epochs: 4  # passes over each batch (with 2 passes and β over half of 1.84 M frames: 58 % val success at 45 min, vs 76 %)
  lr: 1.0e-3  # Adam learning rate: a supervised loss on a small network
  lr_decay: linear  # to 0 at total_frames (a constant 1e-3 on one core: 75.5 % val success at 45 min; decayed: 89.5 % at 51 min)
  validation:
    humans: false  # score on human-free validation episodes
