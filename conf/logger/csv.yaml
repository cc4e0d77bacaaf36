# Scalars to CSV files under RUN_DIR/logs (torchrl CSVLogger); metrics.jsonl is always written.
# The schema's default (falcon/trainer/config.py LoggerConfig): this option changes nothing.
