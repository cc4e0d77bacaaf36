# Scalars to an offline W&B run under RUN_DIR/logs (needs the wandb package; `wandb sync` uploads later).
# Schema: falcon/trainer/config.py (LoggerConfig).
backend: wandb  # csv | tensorboard | wandb
log_every: 1  # updates between scalar logs
progress_bar: true  # tqdm bar with frames, fps and ETA
project: falcon  # W&B project name
