# Headless rerun debug stream (falcon/viz/rerun_callback.py): open the file with `rerun FILE.rrd`.
name: rerun  # the stream: rerun
options:
  file: debug.rrd  # file name inside the run folder
  env_indices: [0]  # sub-environments to record
  max_episodes: 20  # episodes written in all (~70 kB per step at 128²)
  every: 1  # record every n-th collected batch
