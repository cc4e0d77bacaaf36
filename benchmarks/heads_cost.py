"""What the SPM auxiliary heads cost in a ``tiny`` PPO update, and each of their speed paths on against off.

(a) One PPO update as the Falcon config runs it (experiment=ablation/falcon
with model.variant=tiny) over a ``(16, 128)`` rollout: B = 16 sub-envs,
rollout 128, 2 epochs x 2 minibatches of 8 whole sequences; per minibatch the
loss forward (trunk once, PPO terms, the count, position and trajectory heads
at ``aux.hidden_size`` and their losses), backward, grad-norm clip and a
fused Adam step, over the ``tiny`` policy at 64² depth. The same update
without the heads (PPO terms only, the policy's parameters only) runs in the
same process, the two alternating; the heads' share is ``(with - without) / with``.

(b) Each speed path of the heads (``aux.*`` keys of
:class:`~falcon.auxiliary.config.AuxConfig`) on against off: over the same
update with heads, and over the heads alone (the three heads and their
losses, forward and backward, on one minibatch; less noisy).

The data are synthetic: random depth and point goals, episode starts drawn
at each step with probability 1/4 (a fresh policy, episodes ~4 steps) or 1/40
(a trained one, ~40 steps), 0..M humans per episode with positions and
futures in the robot frame; every pair of calls gets a new batch, as every
update of a run does. Figures are medians over alternating pairs of the
process's CPU time, one torch thread (so other jobs on the machine slow
neither side).
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from torchrl.data import Categorical

from benchmarks.bench_modules import H, M, _obs_spec
from benchmarks.common import table
from falcon import keys
from falcon.auxiliary.config import AuxConfig
from falcon.auxiliary.registry import HeadSizes, build_aux_heads, build_aux_loss
from falcon.modules.actor_critic import build_policy
from falcon.modules.aux_heads import SPM_HEADS
from falcon.modules.recurrent_core import RECURRENT_STATE_C, RECURRENT_STATE_H
from falcon.modules.sequence_head import set_head_speed_paths
from falcon.trainer.build import build_loss
from falcon.trainer.config import TrainerConfig

VARIANT, SIZE = "tiny", 64
ROLLOUT = (16, 128)  # B sub-envs x rollout steps
TRAINER = TrainerConfig()  # the update's settings: 2 epochs x 2 minibatches, Adam, grad-norm clip, PPO coefficients
#: (label, probability that a step starts a new episode): a fresh policy stops ~1 step in 4, a trained one walks ~40
EPISODES = (("fresh policy, episodes ~4 steps", 0.25), ("trained policy, episodes ~40 steps", 1 / 40))
#: the heads' speed paths: (AuxConfig field, what it does)
TOGGLES = (("packed_episodes", "aux LSTMs over packed episode rows (against padded length groups)"),
           ("fused_attention", "aux attention through scaled_dot_product_attention (against nn.MultiheadAttention)"))


def rollout_data(shape: tuple[int, int], p_start: float, g: torch.Generator, hidden: int, layers: int) -> TensorDict:
    """A ``(B, T)`` batch with everything the Falcon loss reads: observations, PPO targets, privileged humans."""
    b, t = shape
    is_init = torch.rand(b, t, 1, generator=g) < p_start
    is_init[:, 0] = True
    episode = is_init.squeeze(-1).long().cumsum(1)  # (B, T) episode number within the row
    humans = torch.randint(0, M + 1, (b, t + 1), generator=g).gather(1, episode)  # one count per episode
    mask = torch.arange(M)[None, None, :] < humans[..., None]
    pos = torch.randn(b, t, M, 2, generator=g) * 3.0 * mask[..., None]
    future = pos[..., None, :] + 0.1 * torch.randn(b, t, M, H, 2, generator=g).cumsum(-2)
    return TensorDict({
        keys.DEPTH: torch.rand(b, t, 1, SIZE, SIZE, generator=g),
        keys.POINTGOAL: torch.randn(b, t, 3, generator=g),
        keys.PREV_ACTION: torch.randint(0, 5, (b, t), generator=g),
        keys.IS_INIT: is_init,
        RECURRENT_STATE_H: torch.zeros(b, t, layers, hidden),
        RECURRENT_STATE_C: torch.zeros(b, t, layers, hidden),
        keys.ACTION: torch.randint(0, 4, (b, t), generator=g),
        keys.ACTION_LOG_PROB: torch.full((b, t), -1.386) + 0.1 * torch.randn(b, t, generator=g),
        "advantage": torch.randn(b, t, 1, generator=g),
        "value_target": torch.randn(b, t, 1, generator=g),
        keys.STATE_VALUE: torch.randn(b, t, 1, generator=g),  # the collection-time value, for the clipped value loss
        keys.HUMAN_COUNT: humans[..., None],
        keys.HUMAN_MASK: mask,
        keys.HUMAN_POS: pos,
        keys.HUMAN_FUTURE: future * mask[..., None, None],
    }, batch_size=[b, t])


class Update:
    """One PPO update (epochs x minibatches of whole sequences) of the tiny policy, with or without the SPM heads.

    As the trainer builds it (falcon/trainer/build.py, falcon/trainer/ppo_loop.py) from the default
    ``trainer`` and ``aux`` settings: the heads at ``aux.hidden_size`` and ``aux.num_heads``.
    """

    def __init__(self, with_heads: bool, net, heads):
        t, aux = TRAINER, {}
        if with_heads:
            sizes = HeadSizes(net.variant.hidden_size, M, H, AuxConfig.hidden_size, AuxConfig.num_heads)
            aux = {name: (heads[name], build_aux_loss(name, sizes)) for name in SPM_HEADS}
        self.loss = build_loss(net, aux, t, AuxConfig.beta_aux)  # the trainer's objective
        self.params = list(net.network.parameters()) + (list(heads.parameters()) if with_heads else [])
        self.optimizer = torch.optim.Adam(self.params, lr=t.lr, eps=t.adam_eps, fused=True)

    def __call__(self, batch: TensorDict) -> None:
        g = torch.Generator().manual_seed(0)  # the same minibatches on every call
        for _ in range(TRAINER.ppo_epochs):
            for rows in torch.randperm(batch.shape[0], generator=g).tensor_split(TRAINER.num_minibatches):
                out = self.loss(batch[rows])
                total = sum(v for k, v in out.items() if k.startswith("loss_"))
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                torch.nn.utils.clip_grad_norm_(self.params, TRAINER.max_grad_norm)
                self.optimizer.step()


class HeadsPass:
    """The three heads and their losses, forward and backward, over one minibatch (a fixed latent as input)."""

    def __init__(self, heads, latent_size: int):
        sizes = HeadSizes(latent_size, M, H, AuxConfig.hidden_size, AuxConfig.num_heads)
        self.heads, self.latent_size = heads, latent_size
        self.losses = {name: build_aux_loss(name, sizes) for name in SPM_HEADS}

    def __call__(self, batch: TensorDict) -> None:
        td = batch[: batch.shape[0] // TRAINER.num_minibatches].select(
            keys.IS_INIT, keys.HUMAN_COUNT, keys.HUMAN_MASK, keys.HUMAN_POS, keys.HUMAN_FUTURE)
        g = torch.Generator().manual_seed(0)
        td.set(keys.LATENT, torch.randn(*td.shape, self.latent_size, generator=g).requires_grad_(True))
        for p in self.heads.parameters():
            p.grad = None
        total = 0.0
        for name, loss in self.losses.items():
            self.heads[name](td)
            total = total + loss(td)[loss.loss_key]
        total.backward()


def _cpu_seconds(fn: Callable[[], object]) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def alternate(a: Callable[[TensorDict], object], b: Callable[[TensorDict], object],
              batch: Callable[[int], TensorDict], pairs: int, warmup: int = 1) -> tuple[float, float]:
    """Median CPU seconds of ``a`` and of ``b`` over ``pairs`` pairs (after ``warmup``), both on pair k's ``batch(k)``.

    Every pair gets new data (new episode lengths, as every update of a run),
    and the pair's order swaps each time, so neither side always runs first
    on a batch (the first call with a new shape pays the LSTM kernels' set-up).
    """
    times: tuple[list[float], list[float]] = ([], [])
    for k in range(warmup + pairs):
        data = batch(k)
        for i in ((0, 1) if k % 2 == 0 else (1, 0)):
            t = _cpu_seconds(lambda i=i: (a, b)[i](data))
            if k >= warmup:
                times[i].append(t)
    return statistics.median(times[0]), statistics.median(times[1])


def _toggled(update: Callable[[TensorDict], None], heads, field: str, on: bool) -> Callable[[TensorDict], None]:
    def run(batch: TensorDict) -> None:
        set_head_speed_paths(heads, **{field: on})
        try:
            update(batch)
        finally:
            set_head_speed_paths(heads, **{field: True})
    return run


def heads_rows(quick: bool) -> list[dict]:
    """The heads' share of a tiny PPO update and each heads speed path's on/off, one dict per row.

    Each dict: ``row``, ``config_key`` (``None`` for the share rows), ``setting``,
    ``work``, ``on_s`` / ``off_s`` (median CPU seconds per update: with / without
    the heads, or path on / off), ``on_vs_off`` (off / on) and ``heads_share``
    (``(on - off) / on`` for the share rows, else ``None``).
    """
    pairs = 1 if quick else 5
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        net = build_policy(_obs_spec(SIZE), Categorical(4), VARIANT)
        hidden = net.variant.hidden_size
        heads = build_aux_heads(SPM_HEADS, hidden, max_humans=M, horizon=H, hidden_size=AuxConfig.hidden_size,
                                num_heads=AuxConfig.num_heads)
        with_heads, without, heads_pass = Update(True, net, heads), Update(False, net, heads), HeadsPass(heads, hidden)
        work = (f"{VARIANT} {SIZE}² PPO update, {ROLLOUT[0]}x{ROLLOUT[1]} steps, "
                f"{TRAINER.ppo_epochs} epochs x {TRAINER.num_minibatches} minibatches")
        heads_work = (f"3 SPM heads + losses fwd+bwd, one {ROLLOUT[0] // TRAINER.num_minibatches}x{ROLLOUT[1]} "
                      "minibatch")
        rows = []
        for label, p_start in EPISODES:
            def batch(k: int, p_start=p_start) -> TensorDict:
                return rollout_data(ROLLOUT, p_start, torch.Generator().manual_seed(k), hidden, net.variant.lstm_layers)

            on_s, off_s = alternate(with_heads, without, batch, pairs)
            rows.append({"row": "SPM heads (count, position, trajectory) against none", "config_key": None,
                         "setting": label, "work": work, "on_s": on_s, "off_s": off_s, "on_vs_off": off_s / on_s,
                         "heads_share": (on_s - off_s) / on_s})
            for field, what in TOGGLES:
                for fn, fn_work, fn_pairs in ((with_heads, work, pairs), (heads_pass, heads_work, 4 * pairs)):
                    on_s, off_s = alternate(_toggled(fn, heads, field, True), _toggled(fn, heads, field, False),
                                            batch, fn_pairs)
                    rows.append({"row": what, "config_key": f"aux.{field}", "setting": label, "work": fn_work,
                                 "on_s": on_s, "off_s": off_s, "on_vs_off": off_s / on_s, "heads_share": None})
    finally:
        torch.set_num_threads(threads)
    return rows


def section(quick: bool) -> str:
    """The rows as a markdown subsection of the training benchmark's section."""
    load_start = os.getloadavg()[0]
    rows = heads_rows(quick)
    body = [[r["row"], f"`{r['config_key']}`" if r["config_key"] else "-", r["setting"], r["work"],
             f"{r['on_s']:.2f} s", f"{r['off_s']:.2f} s", f"{r['on_vs_off']:.2f}×",
             "-" if r["heads_share"] is None else f"{100 * r['heads_share']:.0f} %"] for r in rows]
    head = ["measured", "config key (off)", "setting", "work", "on (with heads)", "off (without)", "on vs off",
            "heads' share"]
    return "\n".join([
        "### SPM heads in a tiny PPO update",
        "",
        (f"torch {torch.__version__}, 1 intra-op thread, CPU; medians of the process's CPU time per update over "
         "alternating calls. 1-minute load average "
         f"{load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, on {os.cpu_count()} cores."),
        "",
        table(head, body),
    ])


if __name__ == "__main__":
    print(section(quick=True))
