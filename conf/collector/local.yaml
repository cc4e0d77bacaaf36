# One batched env in the trainer's process (the fastest on a few cores): the schema's default
# (falcon/trainer/config.py CollectorConfig; falcon/trainer/collection/). This option changes nothing.
