# falcon-train: one PPO training run (SPEC §7). A run must choose an experiment:
#   falcon-train experiment=quickstart
#   falcon-train experiment=pointnav_pretrain
#   falcon-train -m experiment=ablation/pointnav,ablation/falcon seed=0,1,2 init_from=PATH
# Every key, its type, default and comment: falcon/trainer/config.py (TrainConfig: seed, resume, init_from, ...).
# The group options below and the experiments hold only what they change (tests/test_config_defaults.py).
defaults:
  - falcon_train_schema  # the typed schema (falcon/trainer/config.py), registered by falcon-train
  - _self_
  - env: socialnav  # the SocialNav env (conf/env/)
  - reward: socialnav  # SPEC §4 reward weights (conf/reward/)
  - model: falcon_mini  # policy network size (conf/model/)
  - aux: none  # auxiliary heads and losses (conf/aux/)
  - trainer: ppo  # PPO settings (conf/trainer/)
  - collector: local  # where rollouts are collected: local | multiprocess | ray (conf/collector/)
  - logger: csv  # where scalars go (conf/logger/)
  - viz: none  # debug stream fed from each collected batch (conf/viz/)
  - experiment: ???  # which run (conf/experiment/): a run must choose
  - repro: null  # a reproduction sweep over experiments and seeds (conf/repro/): falcon-train -m repro=table2

hydra:
  run:
    dir: outputs/${name}/seed${seed}  # one folder per (experiment, seed), so resume=true finds it again
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}  # the folder falcon-report ablation reads
    subdir: ${name}/seed${seed}  # one run per (experiment, seed) inside the sweep
