# PPO (SPEC §7): the schema's defaults are the authors' values (falcon/trainer/config.py TrainerConfig,
# every key commented there: total_frames, rollout_length, lr, ...). What each loss choice follows:
# - the clipped objective, clip_epsilon, critic_coeff, entropy_coeff, unnormalised advantages: the paper's values;
# - trainer.value_loss: the release's PPO (habitat-baselines' use_clipped_value_loss: 1/2 max((V-R)^2, (V_clip-R)^2)
#   times the value coefficient), not torchrl's smooth-L1 default (value_loss=smooth_l1 keeps that);
# - trainer.lr_decay: none, a constant lr (SPEC §7 names no schedule); linear is habitat-baselines' use_linear_lr_decay;
# - the aux losses (falcon/losses/aux_spm.py): the paper's (1/|M|) sum ||.||^2, summed over coordinates (and the H
#   future steps), averaged over the present humans.
# This option changes only:
validation:
  episodes: 100  # episodes scored at the end of training (the schema's 0 skips validation, for runs from Python)
