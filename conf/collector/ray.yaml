# K Ray actors (torchrl RayCollector, synchronous), each stepping its own batched env of env.num_envs / K
# sub-envs with a CPU copy of the policy; the learner stays here and sends its weights after each update.
#   falcon-train experiment=quickstart collector=ray                                  # one machine
#   falcon-train experiment=quickstart collector=ray collector.ray_address=auto collector.num_workers=32  # a cluster
# Needs the ray extra: pip install 'falcon-socialnav[ray]'.
# Schema (ray_address, ray_num_cpus, cpus_per_worker, ...): falcon/trainer/config.py (CollectorConfig).
backend: ray  # local | multiprocess | ray (falcon/trainer/collection/)
num_workers: 2  # Ray worker actors; must divide env.num_envs (the cluster must offer num_workers x cpus_per_worker)
