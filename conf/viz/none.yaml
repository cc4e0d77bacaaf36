# No debug stream: the schema's default (falcon/trainer/config.py VizConfig). Streams are registered in
# falcon/trainer/callbacks.py (VIZ_FACTORIES). This option changes nothing.
