# @package _global_
# The paper's Table II (and Table I's learned rows) on a 2-core machine, resumable (RESULTS.md, docs/reproduce.md):
#   pip install -e '.[repro]'                  # the joblib launcher: two runs side by side
#   falcon-train -m repro=table2              # every experiment/ablation/* row x seeds 1, 2, 3
#   falcon-report repro results/table2 --write RESULTS.md
# Each run fine-tunes the shipped start tiny-64 (tiny, 64x64) for the same frame budget on one core, then scores its final
# policy on social-proc-home/test and social-proc-hall/test (every episode, with humans, sampled actions; no
# checkpoint is chosen) and its saved policies on 50 val episodes (the learning curve), and leaves its small
# folder in results/table2/<name>/seed<k>/ (falcon/cli/train_export.py). A run whose folder holds done.json is
# skipped and an interrupted one resumes from its newest full checkpoint, so the same command continues a sweep.
defaults:
  - override /hydra/launcher: joblib
  - override /model: tiny

hydra:
  launcher:
    n_jobs: 2  # runs side by side, one core each
  sweeper:
    params:
      seed: 1,2,3  # training seeds (first: every row's seed 1 runs before any seed 2)
      experiment: ablation/pointnav,ablation/count,ablation/pos,ablation/traj,ablation/scp,ablation/spm,ablation/falcon,ablation/proximity,ablation/falcon_scp50  # Table II's rows in order, Proximity-Aware, the scaled-SCP row (x50) beyond the paper
  sweep:
    dir: outputs/repro_table2  # the runs' checkpoints (not committed); stable, so an interrupted run resumes
    subdir: ${name}/seed${seed}  # one run dir per (row, seed)

init_from: pretrained:tiny-64  # the start every committed row fine-tuned (pretrained:auto now picks tiny-64-v2, which supersedes it)
resume: true  # continue a run interrupted in an earlier session (a new run when its folder holds no checkpoint)
env:
  resolution: 64  # the shipped start's
  renderer_threads: 1  # one core per run
trainer:
  total_frames: 512000  # the frame budget of every run (250 updates of 16 x 128; a saved policy, a curve point, every 50)
  num_threads: 1  # one core per run
  validation:
    episodes: 0  # the export below scores the run
export:
  dir: results/table2/${name}/seed${seed}  # the small folder committed per run (falcon/cli/train_export.py)
  evaluate: [social-proc-home/test, social-proc-hall/test]  # the final policy on every test episode, with humans
  curve_episodes: 50  # each saved policy on the first 50 val episodes, with humans: the learning curve
