# Headless rerun debug stream (falcon/viz/rerun_callback.py): open the file with `rerun FILE.rrd`.
# Its options and their defaults: OPTIONS in falcon/viz/rerun_callback.py, each commented there; change one
# with +viz.options.max_episodes=5. Schema: falcon/trainer/config.py (VizConfig).
name: rerun  # the stream: rerun
