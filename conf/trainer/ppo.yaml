# PPO (SPEC §7): the schema's defaults are the authors' values (falcon/trainer/config.py TrainerConfig,
# every key commented there: total_frames, rollout_length, lr, ...). This option changes only:
validation:
  episodes: 100  # episodes scored at the end of training (the schema's 0 skips validation, for runs from Python)
