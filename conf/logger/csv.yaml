# Scalars to CSV files under RUN_DIR/logs (torchrl CSVLogger); metrics.jsonl is always written.
# Schema: falcon/trainer/config.py (LoggerConfig).
backend: csv  # csv | tensorboard | wandb
log_every: 1  # updates between scalar logs
progress_bar: true  # tqdm bar with frames, fps and ETA
project: falcon  # W&B project (wandb only)
