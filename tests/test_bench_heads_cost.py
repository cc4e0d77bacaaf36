"""The heads-cost benchmark's update is the trainer's: it runs on its synthetic batch and changes the weights."""

import torch
from torchrl.data import Categorical

from benchmarks.bench_modules import H, M, _obs_spec
from benchmarks.heads_cost import SIZE, VARIANT, HeadsPass, Update, rollout_data
from falcon.auxiliary.config import AuxConfig
from falcon.auxiliary.registry import build_aux_heads
from falcon.modules.actor_critic import build_policy
from falcon.modules.aux_heads import SPM_HEADS


def test_the_update_with_and_without_heads_runs_on_the_benchmark_batch_and_moves_most_weights():
    torch.manual_seed(0)
    net = build_policy(_obs_spec(SIZE), Categorical(4), VARIANT)
    heads = build_aux_heads(SPM_HEADS, net.variant.hidden_size, max_humans=M, horizon=H,
                            hidden_size=AuxConfig.hidden_size, num_heads=AuxConfig.num_heads)
    batch = rollout_data((4, 8), 0.25, torch.Generator().manual_seed(1), net.variant.hidden_size, net.variant.lstm_layers)
    for with_heads in (True, False):
        update = Update(with_heads, net, heads)
        before = [p.detach().clone() for p in update.params]
        update(batch)  # the trainer's loss: the clipped value loss reads the collection-time state value
        moved = [not torch.equal(b, p) for b, p in zip(before, update.params)]
        assert sum(moved) > len(moved) // 2
    HeadsPass(heads, net.variant.hidden_size)(batch)
    assert all(p.grad is not None for p in heads.parameters())
