# K worker processes (torchrl MultiSyncCollector), each stepping its own batched env of env.num_envs / K sub-envs
# with a CPU copy of the policy; the learner stays here and sends its weights after each update.
#   falcon-train experiment=quickstart collector=multiprocess collector.num_workers=4
# Schema (worker_threads, max_worker_restarts, ...): falcon/trainer/config.py (CollectorConfig).
backend: multiprocess  # local | multiprocess | ray (falcon/trainer/collection/)
num_workers: 2  # worker processes; must divide env.num_envs
