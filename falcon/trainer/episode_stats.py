"""Per-batch training statistics: reward terms per step and per episode, episode metrics.

The env's reward stack (``falcon/envs/transforms/stack.py``) keeps running
episode totals of the reward (``keys.EPISODE_REWARD``) and of every term
(``keys.EPISODE_REWARD_TERMS``), and the env writes running per-episode
metrics (``keys.EPISODE_METRICS``); all are final at the steps where ``done``
is True, which is where they are read here. So no state is carried between
batches.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from falcon import keys


def _leaves(td: TensorDictBase, key: str) -> dict[str, torch.Tensor]:
    if key not in td.keys():
        return {}
    sub = td.get(key)
    return {name: sub.get(name) for name in sorted(sub.keys())}


def batch_statistics(batch: TensorDictBase) -> dict[str, float]:
    """Scalars of one collected ``(B, T)`` batch.

    Names:

    - ``reward/step_mean`` and ``reward/<term>_step_mean`` for each ``keys.R_*`` term;
    - over the episodes that ended in the batch: ``episode/return``,
      ``episode/<term>_sum``, ``episode/<metric>`` (``keys.METRIC_NAMES``
      but ``episode_index``), and ``episode/count`` (always written).
    """
    nxt = batch.get("next")
    done = nxt.get("done").squeeze(-1)
    out = {"reward/step_mean": float(nxt.get(keys.REWARD).double().mean())}
    for name, value in _leaves(nxt, keys.REWARD_TERMS).items():
        out[f"reward/{name}_step_mean"] = float(value.double().mean())
    finished = int(done.sum())
    out["episode/count"] = float(finished)
    if not finished:
        return out
    if keys.EPISODE_REWARD in nxt.keys():
        out["episode/return"] = float(nxt.get(keys.EPISODE_REWARD)[done].double().mean())
    for name, value in _leaves(nxt, keys.EPISODE_REWARD_TERMS).items():
        out[f"episode/{name}_sum"] = float(value[done].double().mean())
    for name, value in _leaves(nxt, keys.EPISODE_METRICS).items():
        if name != "episode_index":
            out[f"episode/{name}"] = float(value[done].double().mean())
    return out

