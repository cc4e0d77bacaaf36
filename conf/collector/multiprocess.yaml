# K worker processes (torchrl MultiSyncCollector), each stepping its own batched env of env.num_envs / K sub-envs
# with a CPU copy of the policy; the learner stays here and sends its weights after each update.
#   falcon-train experiment=quickstart collector=multiprocess collector.num_workers=4
# Schema: falcon/trainer/config.py (CollectorConfig).
backend: multiprocess  # local | multiprocess | ray (falcon/trainer/collectors.py)
num_workers: 2  # worker processes; must divide env.num_envs
worker_threads: 1  # torch threads per worker process (1: its renderer casts rays on its share of the cores, see env.renderer_threads)
ray_address: null  # ray only: null starts a one-machine cluster on loopback; "auto" or "HOST:PORT" joins a running one
ray_num_cpus: null  # ray only, local cluster: CPUs it offers (null: every core)
cpus_per_worker: 1.0  # ray only: CPUs reserved for each worker actor
max_worker_restarts: 3  # multiprocess, ray: dead workers replaced per run; past that the run stops with a resumable checkpoint
