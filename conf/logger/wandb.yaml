# Scalars to an offline W&B run under RUN_DIR/logs (needs the wandb package; `wandb sync` uploads later).
# Schema (project, ...): falcon/trainer/config.py (LoggerConfig).
backend: wandb  # csv | tensorboard | wandb
