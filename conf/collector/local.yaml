# One batched env in the trainer's process (the fastest on a few cores). Schema: falcon/trainer/config.py (CollectorConfig).
backend: local  # local | multiprocess | ray (falcon/trainer/collectors.py)
num_workers: 1  # local: always 1 (the trainer's own batched env of env.num_envs sub-envs)
worker_threads: 1  # torch threads per worker process (unused by local)
ray_address: null  # ray only: null starts a one-machine cluster on loopback; "auto" or "HOST:PORT" joins a running one
ray_num_cpus: null  # ray only, local cluster: CPUs it offers (null: every core)
cpus_per_worker: 1.0  # ray only: CPUs reserved for each worker actor
max_worker_restarts: 3  # multiprocess, ray: dead workers replaced per run; past that the run stops with a resumable checkpoint
