# Scalars to TensorBoard event files under RUN_DIR/logs (needs the tensorboard package).
# Schema: falcon/trainer/config.py (LoggerConfig).
backend: tensorboard  # csv | tensorboard | wandb
log_every: 1  # updates between scalar logs
progress_bar: true  # tqdm bar with frames, fps and ETA
project: falcon  # W&B project (wandb only)
