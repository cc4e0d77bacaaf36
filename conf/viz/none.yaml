# No debug stream. Streams are registered in falcon/trainer/callbacks.py (VIZ_FACTORIES).
# Schema: falcon/trainer/config.py (VizConfig).
name: none  # the stream: none
options: {}  # options of the chosen stream
