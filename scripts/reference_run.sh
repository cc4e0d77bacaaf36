#!/usr/bin/env bash
# The CPU reference run recorded in RESULTS.md: PointNav pretraining, Falcon fine-tuning
# (tiny model, 64² depth), and Table I for A*, ORCA, PointNav and Falcon on both datasets.
# Run from an empty folder; outputs/ and results/ are written there. Training uses one core
# (one torch thread, one ray-casting thread) so that the other stays free for evaluation.
set -euo pipefail
COMMON="model=tiny env.resolution=64 env.num_envs=8 trainer.rollout_length=64 trainer.num_threads=1 env.renderer_threads=1 trainer.validation.episodes=50"
stage="${1:-all}"
if [[ $stage == all || $stage == train ]]; then
  falcon-train experiment=pointnav_pretrain $COMMON trainer.lr=1e-3 trainer.total_frames=800000 name=ref_pointnav_tiny
  falcon-train experiment=ablation/falcon $COMMON trainer.lr=5e-4 trainer.total_frames=1228800 name=ref_falcon_tiny \
    init_from=outputs/ref_pointnav_tiny/seed0/checkpoints/policy_final.pt
fi
if [[ $stage == all || $stage == baselines ]]; then
  for s in 0 1 2; do for d in home hall; do
    falcon-eval policy=astar dataset=social-proc-$d split=test seed=$s out=results/astar_${d}_s$s name=A*
    falcon-eval policy=orca  dataset=social-proc-$d split=test seed=$s out=results/orca_${d}_s$s name=ORCA record=true
  done; done
fi
if [[ $stage == all || $stage == learned ]]; then
  for s in 0 1 2; do for d in home hall; do
    falcon-eval policy=outputs/ref_pointnav_tiny/seed0/checkpoints/policy_final.pt name=PointNav-tiny \
      dataset=social-proc-$d split=test seed=$s out=results/pointnav_${d}_s$s
    falcon-eval policy=outputs/ref_falcon_tiny/seed0/checkpoints/policy_final.pt name=Falcon-tiny \
      dataset=social-proc-$d split=test seed=$s out=results/falcon_${d}_s$s record=true
  done; done
fi
if [[ $stage == all || $stage == report ]]; then
  falcon-report table results --out results/report
  falcon-report plots results --out results/report
fi
