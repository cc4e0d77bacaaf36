"""Policy network throughput: forward and forward+backward samples/s per variant and depth size.

For ``tiny``, ``falcon_mini`` and ``falcon`` at 64² and 128² depth:

- forward: one collection step of the policy (trunk + actor head + sampling)
  on a batch of single steps, under ``no_grad``;
- forward+backward: a recurrent minibatch of ``envs × T`` sequences with
  episode starts inside, trunk once + actor and critic heads, backward;
  once more with the three SPM heads on the same latent (Falcon's training step).

Baselines in the same run: the default (eager, fp32) against the bf16
encoder; and, for the forward pass, one intra-op thread (the main table's
setting) against torch's default thread count. On the shared 2-core machine
two threads oversubscribe the cores as soon as anything else runs, and a
collector's env stepping shares the same cores anyway. Each speed path on
against off: ``bench_speed_paths.py``.
"""

from __future__ import annotations

import os

import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.modules import set_recurrent_mode

from benchmarks.common import median_seconds, table
from falcon import keys
from falcon.modules.actor_critic import build_policy
from falcon.modules.aux_heads import SPM_HEADS, build_aux_heads
from falcon.modules.param_count import numel
from falcon.modules.visual_encoder import set_encoder_precision

VARIANTS = ("tiny", "falcon_mini", "falcon")
SIZES = (64, 128)
M, H = 6, 5
TARGET_TINY_FWD = 1000.0  # samples/s: tiny at 64² should not throttle a ~1,700 frames/s CPU collector


def _obs_spec(size: int) -> Composite:
    return Composite(
        {
            keys.DEPTH: Bounded(0.0, 1.0, (1, size, size)),
            keys.POINTGOAL: Unbounded((3,)),
            keys.PREV_ACTION: Categorical(5),
        }
    )


def _inputs(batch: tuple[int, ...], size: int, g: torch.Generator) -> TensorDict:
    td = TensorDict(
        {
            keys.DEPTH: torch.rand(*batch, 1, size, size, generator=g),
            keys.POINTGOAL: torch.randn(*batch, 3, generator=g),
            keys.PREV_ACTION: torch.randint(0, 5, batch, generator=g),
            keys.IS_INIT: torch.rand(*batch, 1, generator=g) < 0.05,
        },
        batch_size=batch,
    )
    if len(batch) == 2:
        td[keys.IS_INIT][:, 0] = True
        count = torch.randint(0, M + 1, (*batch, 1), generator=g)
        td.set(keys.HUMAN_COUNT, count)
        td.set(keys.HUMAN_POS, torch.randn(*batch, M, 2, generator=g))
    return td


def _forward(net, td: TensorDict):
    def run():
        with torch.no_grad(), set_interaction_type(InteractionType.RANDOM):
            net.policy(td)

    return run


def _forward_backward(net, td: TensorDict, heads=None):
    params = list(net.parameters()) + (list(heads.parameters()) if heads is not None else [])

    def run():
        for p in params:
            p.grad = None
        with set_recurrent_mode(True):
            out = net.trunk(td.clone(recurse=False))
        net.actor_head(out)
        net.critic_head(out)
        loss = -torch.log_softmax(out[keys.LOGITS], -1)[..., 0].mean() + out[keys.STATE_VALUE].square().mean()
        if heads is not None:
            for name in SPM_HEADS:
                heads[name](out)
            loss = loss + sum(out[k].square().mean() for k in (keys.AUX_COUNT_LOGITS, keys.AUX_HUMAN_POS, keys.AUX_HUMAN_FUTURE))
        loss.backward()

    return run


def _thread_rows(fwd_batch: int, repeats: int, warmup: int, variants, default_threads: int) -> list[list[str]]:
    """Forward samples/s at 64² with one thread and with torch's default thread count."""
    g = torch.Generator().manual_seed(1)
    rows = []
    for variant in variants:
        torch.manual_seed(0)
        net = build_policy(_obs_spec(64), Categorical(4), variant)
        td = _inputs((fwd_batch,), 64, g)
        rates = {}
        for threads in (1, default_threads):
            torch.set_num_threads(threads)
            rates[threads] = fwd_batch / median_seconds(_forward(net, td), repeats, warmup)
        rows.append([variant, "64²", f"{rates[1]:,.0f}", f"{rates[default_threads]:,.0f} ({rates[default_threads] / rates[1]:.2f}×)"])
    return rows


def run(quick: bool) -> str:
    default_threads = torch.get_num_threads()
    load_start = os.getloadavg()[0]
    try:
        torch.set_num_threads(1)
        text = _run(quick, default_threads)
    finally:
        torch.set_num_threads(default_threads)
    return (text + f"\nWall-clock figures; 1-minute load average (`uptime`) {load_start:.1f} at the start, "
            f"{os.getloadavg()[0]:.1f} at the end, on {os.cpu_count()} cores (above the core count, other jobs "
            "shared the machine: the 2-thread column suffers most).\n")


def _run(quick: bool, default_threads: int) -> str:
    fwd_batch, envs, steps = (8, 4, 4) if quick else (32, 16, 8)
    repeats, warmup = (1, 1) if quick else (5, 2)
    g = torch.Generator().manual_seed(0)
    rows = []
    tiny64 = None
    for variant in VARIANTS:
        for size in SIZES:
            torch.manual_seed(0)
            net = build_policy(_obs_spec(size), Categorical(4), variant)
            heads = build_aux_heads(SPM_HEADS, net.variant.hidden_size, max_humans=M, horizon=H)
            step_td, seq_td = _inputs((fwd_batch,), size, g), _inputs((envs, steps), size, g)
            n_seq = envs * steps
            res = {}
            res["fwd", "fp32"] = fwd_batch / median_seconds(_forward(net, step_td), repeats, warmup)
            res["bwd", "fp32"] = n_seq / median_seconds(_forward_backward(net, seq_td), repeats, warmup)
            set_encoder_precision(net.network, "bf16")
            res["fwd", "bf16"] = fwd_batch / median_seconds(_forward(net, step_td), repeats, warmup)
            res["bwd", "bf16"] = n_seq / median_seconds(_forward_backward(net, seq_td), repeats, warmup)
            set_encoder_precision(net.network, "fp32")
            res["spm"] = n_seq / median_seconds(_forward_backward(net, seq_td, heads), repeats, warmup)
            if variant == "tiny" and size == 64:
                tiny64 = res["fwd", "fp32"]
            rows.append(
                [
                    variant,
                    f"{size}²",
                    f"{numel(net.network) / 1e6:.2f} M",
                    f"{res['fwd', 'fp32']:,.0f}",
                    f"{res['bwd', 'fp32']:,.0f}",
                    f"{res['spm']:,.0f}",
                    f"{res['fwd', 'bf16']:,.0f} ({res['fwd', 'bf16'] / res['fwd', 'fp32']:.2f}×)",
                    f"{res['bwd', 'bf16']:,.0f} ({res['bwd', 'bf16'] / res['bwd', 'fp32']:.2f}×)",
                ]
            )
    header = [
        "variant",
        "depth",
        "policy params",
        "fwd samples/s",
        "fwd+bwd samples/s",
        "fwd+bwd + SPM heads",
        "fwd bf16 encoder (vs fp32)",
        "fwd+bwd bf16 encoder (vs fp32)",
    ]
    verdict = "meets" if tiny64 is not None and tiny64 >= TARGET_TINY_FWD else "misses"
    thread_rows = _thread_rows(fwd_batch, repeats, warmup, VARIANTS[:1] if quick else VARIANTS, default_threads)
    torch.set_num_threads(1)
    return (
        "## Policy modules: forward and forward+backward throughput\n\n"
        f"Forward: one policy step (trunk + actor + sampling, no grad) on a batch of {fwd_batch} single steps. "
        f"Forward+backward: recurrent minibatch of {envs} sequences × {steps} steps (episode starts inside), "
        "trunk once + actor and critic heads + backward; the last column adds the count, position and trajectory heads. "
        f"Samples/s = steps processed per second, median of {repeats} after {warmup} warm-up; "
        f"torch {torch.__version__}, 1 intra-op thread, CPU, float32. "
        "Baseline in the same run: eager fp32 against `model.precision=bf16` (the depth encoder under bfloat16 "
        "autocast). Each speed path on against off: the speed-paths section.\n\n"
        + table(header, rows)
        + f"\n\nThreads baseline (forward, batch {fwd_batch}): one intra-op thread against torch's default "
        f"({default_threads}) on this machine.\n\n"
        + table(["variant", "depth", "fwd samples/s, 1 thread", f"fwd samples/s, {default_threads} threads (vs 1)"], thread_rows)
        + f"\n\nTarget: `tiny` at 64² forward ≥ {TARGET_TINY_FWD:,.0f} samples/s so the policy does not throttle "
        f"a CPU collector (~1,700 frames/s for a toy recurrent loop, TORCHRL.md): measured {tiny64:,.0f}, {verdict} it.\n"
    )


if __name__ == "__main__":
    print(run(quick=True))
