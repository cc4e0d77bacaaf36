"""Every speed path of the policy and its update, on against off in one run.

Each path computes the same function as the plain PyTorch code it replaces
(tests/test_encoder_speedups.py, tests/test_speed_path_toggles.py) and has a
config key that switches it off; a path stays in the code only while its row
here shows it paying. Measured on ``falcon_mini`` at 64² (the CPU training
target), one torch thread:

- ``model.small_map_convs``: the ResNet convs on ≤ 4-cell maps as one dense GEMM;
- ``model.channels_last_pool``: the stem max-pool in channels-last memory;
- ``model.precision``: the depth encoder under bf16 autocast (against fp32);
- ``model.channels_last_cnn``: the ``tiny`` policy's small CNN in
  channels-last memory (against NCHW), for a collection step and a training
  minibatch;
- ``aux.group_by_length``: the aux heads' episode segments run in groups of
  similar length (against every segment padded to the batch's longest), for a
  fresh policy's short episodes and for a trained policy's longer ones;
- ``model.encoder_chunk_mib``: a training minibatch through the depth encoder
  in pieces of at most that many MiB of feature maps (against one call), on
  ``falcon`` at 128² under bf16, where a minibatch's maps take gigabytes (at
  ``falcon_mini`` 64² the default budget holds a whole minibatch: one call);
- ``model.segment_lstm``: the trunk's LSTM over a training minibatch as one
  fused call per group of episode segments (against torchrl's packed
  sequence, which PyTorch's CPU LSTM runs step by step), on ``tiny`` and
  ``falcon_mini`` for a fresh policy's short episodes and a trained one's;
- ``trainer.reuse_freed_memory``: glibc keeps freed blocks for reuse, against
  its default (every large block a fresh, zero-filled mmap). A process-wide
  setting, so the two sides run as two processes side by side, each timing
  the same forward+backward passes over a training-sized minibatch (the
  memory benchmark runs it over whole training runs, beside the memory cap).

The on and off calls alternate (on, off, on, off, ...), so drift on a shared
machine hits both; each figure is the median over the pairs of the process's
CPU time, not wall time, so that other jobs on the machine slow neither side
(with one thread the CPU time is the work done).
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from torchrl.data import Categorical

from benchmarks.bench_modules import M, _forward, _forward_backward, _inputs, _obs_spec
from benchmarks.common import table
from falcon import keys
from falcon.modules.actor_critic import build_policy
from falcon.modules.aux_heads import SPM_HEADS, build_aux_heads
from falcon.modules.recurrent_core import set_segment_lstm
from falcon.modules.sequence_head import set_head_speed_paths, set_length_grouping
from falcon.modules.visual_encoder import set_encoder_chunking, set_encoder_precision, set_encoder_speed_paths
from falcon.trainer.config import ModelConfig

VARIANT, SIZE = "falcon_mini", 64
STEP_BATCH = 16  # a collection step: B = 16 sub-envs (the training benchmark's)
SEQ_SHAPE = (8, 32)  # a minibatch of 8 sequences x 32 steps
AUX_SHAPE = (8, 128)  # aux heads over 8 whole 128-step rollouts (a minibatch of the training config)
ALLOC_SHAPE = (8, 128)  # the training config's minibatch: 16 sub-envs x 128 steps / 2 minibatches
#: (label, probability that a step starts a new episode): a fresh policy stops ~1 step in 4, a trained one walks ~40
EPISODES = (("fresh policy, episodes ~4 steps", 0.25), ("trained policy, episodes ~40 steps", 1 / 40))


def _cpu_seconds(fn: Callable[[], object]) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def on_off(fn: Callable[[], object], switch: Callable[[bool], object], pairs: int, warmup: int = 1) -> tuple[float, float]:
    """Median CPU seconds of ``fn`` with ``switch(True)`` and with ``switch(False)``, the calls alternating."""
    times: dict[bool, list[float]] = {True: [], False: []}
    try:
        for k in range(warmup + pairs):
            for on in (True, False):
                switch(on)
                t = _cpu_seconds(fn)
                if k >= warmup:
                    times[on].append(t)
    finally:
        switch(True)
    return statistics.median(times[True]), statistics.median(times[False])


def _row(path: str, key: str, setting: str, work: str, units: float, on_s: float, off_s: float,
         unit: str = "samples/s") -> list[str]:
    return [path, f"`{key}`", setting, work, f"{units / on_s:,.0f} {unit}", f"{units / off_s:,.0f} {unit}",
            f"{off_s / on_s:.2f}×"]


def _encoder_rows(pairs: int) -> list[list[str]]:
    torch.manual_seed(0)
    net = build_policy(_obs_spec(SIZE), Categorical(4), VARIANT)
    g = torch.Generator().manual_seed(0)
    step_td, seq_td = _inputs((STEP_BATCH,), SIZE, g), _inputs(SEQ_SHAPE, SIZE, g)
    n_seq = SEQ_SHAPE[0] * SEQ_SHAPE[1]
    passes = ((f"forward, batch {STEP_BATCH}", STEP_BATCH, _forward(net, step_td)),
              (f"fwd+bwd, {SEQ_SHAPE[0]}x{SEQ_SHAPE[1]} steps", n_seq, _forward_backward(net, seq_td)))
    paths = (("dense GEMM on small maps", "model.small_map_convs",
              lambda on: set_encoder_speed_paths(net.network, small_map_convs=on)),
             ("channels-last stem max-pool", "model.channels_last_pool",
              lambda on: set_encoder_speed_paths(net.network, channels_last_pool=on)))
    rows = []
    for precision in ("fp32", "bf16"):
        set_encoder_precision(net.network, precision)
        for path, key, switch in paths:
            for work, units, fn in passes:
                rows.append(_row(path, key, precision, work, units, *on_off(fn, switch, pairs)))
    set_encoder_precision(net.network, "fp32")
    for work, units, fn in passes:
        on_s, off_s = on_off(fn, lambda on: set_encoder_precision(net.network, "bf16" if on else "fp32"), pairs)
        rows.append(_row("bf16 encoder (against fp32)", "model.precision=bf16", "both paths on", work, units,
                         on_s, off_s))
    return rows


def _aux_rows(pairs: int) -> list[list[str]]:
    torch.manual_seed(0)
    hidden = build_policy(_obs_spec(SIZE), Categorical(4), VARIANT).variant.hidden_size
    heads = build_aux_heads(SPM_HEADS, hidden, max_humans=M, horizon=5)
    set_head_speed_paths(heads, packed_episodes=False)  # grouping is a path of the padded segments
    b, t = AUX_SHAPE
    rows = []
    for label, p_start in EPISODES:
        g = torch.Generator().manual_seed(1)
        td = TensorDict({keys.LATENT: torch.randn(b, t, hidden, generator=g),
                         keys.IS_INIT: (torch.rand(b, t, 1, generator=g) < p_start),
                         keys.HUMAN_COUNT: torch.randint(0, M + 1, (b, t, 1), generator=g),
                         keys.HUMAN_POS: torch.randn(b, t, M, 2, generator=g)}, batch_size=[b, t])
        params = list(heads.parameters())

        def run(td=td, params=params):
            for p in params:
                p.grad = None
            out = td.clone(recurse=False)
            for name in SPM_HEADS:
                heads[name](out)
            sum(out[k].square().mean() for k in (keys.AUX_COUNT_LOGITS, keys.AUX_HUMAN_POS,
                                                 keys.AUX_HUMAN_FUTURE)).backward()

        on_s, off_s = on_off(run, lambda on: set_length_grouping(heads, on), pairs)
        rows.append(_row("length-grouped aux segments", "aux.group_by_length", label,
                         f"3 SPM heads fwd+bwd, {b}x{t} steps", b * t, on_s, off_s))
    return rows


CNN_VARIANT = "tiny"  # the small CNN encoder's variant


def _cnn_rows(pairs: int) -> list[list[str]]:
    torch.manual_seed(0)
    net = build_policy(_obs_spec(SIZE), Categorical(4), CNN_VARIANT)
    g = torch.Generator().manual_seed(0)
    b, t = ALLOC_SHAPE
    passes = ((f"forward, batch {STEP_BATCH}", STEP_BATCH, _forward(net, _inputs((STEP_BATCH,), SIZE, g))),
              (f"fwd+bwd, {b}x{t} steps", b * t, _forward_backward(net, _inputs(ALLOC_SHAPE, SIZE, g))))
    return [_row("small CNN in channels-last memory (against NCHW)", "model.channels_last_cnn",
                 f"`{CNN_VARIANT}`, fp32", work, units,
                 *on_off(fn, lambda on: set_encoder_speed_paths(net.network, channels_last_cnn=on), pairs))
            for work, units, fn in passes]


SEGMENT_VARIANTS = ("tiny", "falcon_mini")  # the trunk LSTM's share of an update is largest on small encoders


def _segment_lstm_rows(pairs: int) -> list[list[str]]:
    b, t = ALLOC_SHAPE
    rows = []
    for variant in SEGMENT_VARIANTS:
        torch.manual_seed(0)
        net = build_policy(_obs_spec(SIZE), Categorical(4), variant)
        for label, p_start in EPISODES:
            g = torch.Generator().manual_seed(1)
            td = _inputs(ALLOC_SHAPE, SIZE, g)
            td.set(keys.IS_INIT, torch.rand(b, t, 1, generator=g) < p_start)
            td[keys.IS_INIT][:, 0] = True
            on_s, off_s = on_off(_forward_backward(net, td), lambda on: set_segment_lstm(net.network, on), pairs)
            rows.append(_row("trunk LSTM in fused calls per segment group (against torchrl's packed sequence)",
                             "model.segment_lstm", f"`{variant}`, fp32, {label}", f"fwd+bwd, {b}x{t} steps",
                             b * t, on_s, off_s))
    return rows


CHUNK_VARIANT, CHUNK_SIZE = "falcon", 128  # where a minibatch's feature maps take gigabytes


def _chunk_rows(pairs: int, seq_shape: tuple[int, int]) -> list[list[str]]:
    torch.manual_seed(0)
    net = build_policy(_obs_spec(CHUNK_SIZE), Categorical(4), CHUNK_VARIANT)
    set_encoder_precision(net.network, "bf16")
    budget = ModelConfig().encoder_chunk_mib
    (cap,) = set_encoder_chunking(net.network, budget)
    fn = _forward_backward(net, _inputs(seq_shape, CHUNK_SIZE, torch.Generator().manual_seed(0)))
    on_s, off_s = on_off(fn, lambda on: set_encoder_chunking(net.network, budget if on else None), pairs)
    b, t = seq_shape
    return [_row("depth encoder in pieces (against one call)", "model.encoder_chunk_mib=null",
                 f"`{CHUNK_VARIANT}` {CHUNK_SIZE}², bf16; {budget:,.0f} MiB: {cap} samples a call",
                 f"fwd+bwd, {b}x{t} steps", b * t, on_s, off_s)]


def _adam_rows(pairs: int) -> list[list[str]]:
    torch.manual_seed(0)
    net = build_policy(_obs_spec(SIZE), Categorical(4), VARIANT)
    heads = build_aux_heads(SPM_HEADS, net.variant.hidden_size, max_humans=M, horizon=5)
    params = list(net.parameters()) + list(heads.parameters())
    for p in params:
        p.grad = torch.randn_like(p)
    optimizers = {on: torch.optim.Adam(params, lr=1e-6, fused=on) for on in (True, False)}
    current = {}
    on_s, off_s = on_off(lambda: current["opt"].step(), lambda on: current.__setitem__("opt", optimizers[on]), pairs)
    millions = sum(p.numel() for p in params) / 1e6
    return [_row("fused Adam (against torch's default)", "trainer.fused_adam", "fp32",
                 f"one step, {millions:.1f} M parameters", 1, on_s, off_s, unit="steps/s")]


def allocator_child(reuse: bool, passes: int) -> dict:
    """In a fresh process: median CPU seconds and minor page faults of a fwd+bwd pass, with or without reuse."""
    from falcon.trainer.allocator import reuse_freed_memory

    applied = reuse and reuse_freed_memory()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = build_policy(_obs_spec(SIZE), Categorical(4), VARIANT)
    fn = _forward_backward(net, _inputs(ALLOC_SHAPE, SIZE, torch.Generator().manual_seed(0)))
    fn()  # warm-up: the heap reaches its working size
    cpu, faults = [], []
    for _ in range(passes):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        cpu.append(_cpu_seconds(fn))
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    return {"applied": bool(applied), "cpu": statistics.median(cpu), "faults": statistics.median(faults)}


def _allocator_rows(passes: int) -> list[list[str]]:
    procs = {reuse: subprocess.Popen([sys.executable, "-m", "benchmarks.bench_speed_paths", "--allocator-child",
                                      "reuse" if reuse else "default", str(passes)], stdout=subprocess.PIPE, text=True)
             for reuse in (True, False)}
    out = {}
    for reuse, proc in procs.items():
        stdout, _ = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"allocator benchmark child (reuse={reuse}) failed (exit {proc.returncode})")
        out[reuse] = json.loads(stdout.strip().splitlines()[-1])
    if not out[True]["applied"]:
        return [["malloc reuses freed blocks", "`trainer.reuse_freed_memory`", "not glibc: no effect here", "-", "-",
                 "-", "-"]]
    b, t = ALLOC_SHAPE
    setting = f"fp32; minor page faults per pass: {out[True]['faults']:,.0f} on, {out[False]['faults']:,.0f} off"
    return [_row("malloc reuses freed blocks (two processes)", "trainer.reuse_freed_memory", setting,
                 f"fwd+bwd, {b}x{t} steps", b * t, out[True]["cpu"], out[False]["cpu"])]


def run(quick: bool) -> str:
    pairs = 1 if quick else 7
    chunk_pairs = 1 if quick else 3
    threads = torch.get_num_threads()
    load_start = os.getloadavg()
    torch.set_num_threads(1)
    try:
        rows = _encoder_rows(pairs) + _cnn_rows(3 * pairs) + _aux_rows(pairs) + _segment_lstm_rows(pairs)
        rows += _adam_rows(3 if quick else 5 * pairs)
        rows += _chunk_rows(chunk_pairs, (2, 128) if quick else ALLOC_SHAPE)  # (~30 s a full pass)
        rows += _allocator_rows(1 if quick else 5)
    finally:
        torch.set_num_threads(threads)
    load_end = os.getloadavg()
    head = ["speed path", "config key (off)", "setting", "work", "on", "off", "on vs off"]
    return "\n".join([
        "## Speed paths: each on against off",
        "",
        (f"`{VARIANT}` at {SIZE}² depth unless the row says otherwise, torch {torch.__version__}, 1 intra-op "
         "thread, CPU; the policy passes as in "
         "the modules section (trunk + actor, and + critic + backward). Each path's on and off calls alternate "
         f"({pairs} pair(s) after a warm-up pair; the encoder-pieces row {chunk_pairs}); figures are medians of "
         "the process's CPU time, so other jobs on "
         "the machine slow neither side. `on vs off` = off time / on time (> 1: the path pays). Every path computes "
         "the same function (tests/test_encoder_speedups.py, tests/test_segment_lstm.py, "
         "tests/test_speed_path_toggles.py); its config key "
         "switches it off. Aux segments: random episode starts at the given rate; off pads every segment to the "
         "batch's longest. The allocator row: two processes side by side (the setting is process-wide), medians "
         "over their passes after a warm-up pass. Machine load (1-minute load average, `uptime`): "
         f"{load_start[0]:.1f} at the start, {load_end[0]:.1f} at the end, on {os.cpu_count()} cores."),
        "",
        table(head, rows),
    ])


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--allocator-child":
        print(json.dumps(allocator_child(sys.argv[2] == "reuse", int(sys.argv[3]))))
    else:
        print(run(quick=True))
