# Scalars to TensorBoard event files under RUN_DIR/logs (needs the tensorboard package).
# Schema: falcon/trainer/config.py (LoggerConfig).
backend: tensorboard  # csv | tensorboard | wandb
