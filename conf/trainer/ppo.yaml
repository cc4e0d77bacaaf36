# PPO (SPEC §7; the authors' values). Schema: falcon/trainer/config.py (TrainerConfig).
total_frames: 15000000  # env steps summed over sub-environments (the paper: ≈15 M)
rollout_length: 128  # T, steps per sub-env per update; frames per update = env.num_envs * T
ppo_epochs: 2  # passes over each batch
num_minibatches: 2  # minibatches per epoch, split along the sub-envs (whole sequences)
lr: 2.5e-4  # Adam learning rate
adam_eps: 1.0e-5  # Adam epsilon
max_grad_norm: 0.2  # gradient-norm clip
gamma: 0.99  # discount per step
gae_lambda: 0.95  # GAE λ
clip_epsilon: 0.2  # PPO ratio clip
critic_coeff: 0.5  # value-loss coefficient
entropy_coeff: 0.01  # entropy-bonus coefficient
beta_main: 1.0  # β_main, weight of the PPO loss in L_total (SPEC §6)
normalize_advantage: false  # the release does not normalise advantages
checkpoint_every: 50  # updates between checkpoints; the envs are reset there (exact resume)
keep_full_checkpoints: 2  # full checkpoints kept (policy-only checkpoints are all kept)
device: cpu  # torch device of the networks: cpu | cuda | cuda:N
num_threads: null  # torch intra-op threads (null: torch's default)
reuse_freed_memory: false  # true: glibc malloc keeps freed memory for reuse (faster CPU updates, the process keeps its footprint; falcon/trainer/allocator.py)
free_memory_slack_mib: 64  # MiB RSS may grow over its footprint after update 2 before malloc's free pages go back to the kernel (keeps long runs flat; falcon/trainer/memory_cap.py); null: never
validation:
  episodes: 100  # episodes scored at the end of training (0 = skip)
  split: val  # dataset split of the validation episodes
  num_envs: 4  # sub-environments of the validation env
  humans: null  # null: as env.humans; false scores human-free episodes
  deterministic: false  # true: greedy actions; false: sampled, as in training
  random_baseline: true  # also score a uniformly random policy on the same episodes
