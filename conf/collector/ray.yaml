# K Ray actors (torchrl RayCollector, synchronous), each stepping its own batched env of env.num_envs / K
# sub-envs with a CPU copy of the policy; the learner stays here and sends its weights after each update.
#   falcon-train experiment=quickstart collector=ray                                  # one machine
#   falcon-train experiment=quickstart collector=ray collector.ray_address=auto collector.num_workers=32  # a cluster
# Needs the ray extra: pip install 'falcon-socialnav[ray]'. Schema: falcon/trainer/config.py (CollectorConfig).
backend: ray  # local | multiprocess | ray (falcon/trainer/collectors.py)
num_workers: 2  # Ray worker actors; must divide env.num_envs
worker_threads: 1  # torch threads per worker actor
ray_address: null  # null starts a one-machine cluster on loopback; "auto" or "HOST:PORT" joins a running one
ray_num_cpus: null  # local cluster only: CPUs it offers (null: every core)
cpus_per_worker: 1.0  # CPUs reserved for each worker actor (the cluster must offer num_workers x this)
max_worker_restarts: 3  # multiprocess, ray: dead workers replaced per run; past that the run stops with a resumable checkpoint
