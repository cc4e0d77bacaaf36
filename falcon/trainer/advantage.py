"""GAE for a recurrent policy, reusing the values computed during collection.

The collection policy runs trunk + critic head once per step, so every frame
of a ``(B, T)`` batch already holds ``V(s_t)`` from the parameters that
collected it. The value of the *next* state is then ``V(s_{t+1})`` from the
same row, except where that row does not continue the episode:

- the batch's last step (``t = T - 1``) and steps whose episode was truncated
  (time limit) need ``V`` of the observation in ``("next", ...)``; the trunk
  is run one step there, from the recurrent state the collection wrote to
  ``("next", recurrent_state)``, so the result equals what a full sequence
  forward would give;
- terminated steps bootstrap nothing (their next value is 0).

So GAE costs ``B`` (+ a few truncated rows) extra trunk steps per batch instead
of a second pass over all ``B x T`` frames.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives.value.functional import generalized_advantage_estimate

from falcon import keys

ADVANTAGE = "advantage"
VALUE_TARGET = "value_target"


@torch.no_grad()
def next_state_values(batch: TensorDictBase, value_module: TensorDictModuleBase) -> torch.Tensor:
    """``V(s_{t+1})`` for every frame of a ``(B, T)`` batch, shaped like ``batch[STATE_VALUE]``.

    Args:
        batch: collected data with ``STATE_VALUE`` at the root and
            ``("next", "done"/"terminated")``; ``("next", ...)`` holds the next
            observations and the recurrent state after each step.
        value_module: trunk + critic head (reads observations, ``is_init`` and
            the recurrent state, writes ``STATE_VALUE``), run in single-step mode.
    """
    value = batch.get(keys.STATE_VALUE)
    done = batch.get(("next", "done"))
    terminated = batch.get(("next", "terminated"))
    next_value = torch.zeros_like(value)
    next_value[:, :-1] = value[:, 1:]
    need = done & ~terminated
    need[:, -1] = ~terminated[:, -1]
    rows, steps = need.squeeze(-1).nonzero(as_tuple=True)
    if len(rows):
        nxt = batch.get("next")[rows, steps]
        inputs = nxt.select(*value_module.in_keys, strict=False)
        next_value[rows, steps] = value_module(inputs).get(keys.STATE_VALUE).to(value.dtype)
    return next_value.masked_fill(terminated, 0.0)


@torch.no_grad()
def compute_gae(batch: TensorDictBase, value_module: TensorDictModuleBase, gamma: float = 0.99,
                gae_lambda: float = 0.95) -> TensorDictBase:
    """Writes ``advantage`` and ``value_target`` (both ``(B, T, 1)``) into ``batch`` and returns it.

    ``gamma`` is the per-step discount and ``gae_lambda`` the GAE λ (SPEC §7: 0.99, 0.95).
    Advantages are not normalised here (the release does not normalise them).
    """
    value = batch.get(keys.STATE_VALUE)
    next_value = next_state_values(batch, value_module)
    reward = batch.get(("next", keys.REWARD)).to(value.dtype)
    advantage, value_target = generalized_advantage_estimate(
        gamma, gae_lambda, value, next_value, reward,
        done=batch.get(("next", "done")), terminated=batch.get(("next", "terminated")), time_dim=-2,
    )
    batch.set(ADVANTAGE, advantage)
    batch.set(VALUE_TARGET, value_target)
    return batch
