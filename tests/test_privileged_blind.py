"""The policy never sees the oracle: changing any privileged key leaves its action logits unchanged."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.modules import set_recurrent_mode

from falcon import keys
from falcon.modules.actor_critic import build_policy
from policy_specs import (  # noqa: F401 (single_thread: autouse fixture)
    action_spec,
    observation_spec,
    observations,
    privileged,
    privileged_keys,
    recurrent_state,
    single_thread,
)

SIZE = 48


def _perturb(value: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    if value.dtype == torch.bool:
        return ~value
    if value.dtype.is_floating_point:
        return value + 1.0 + torch.randn(value.shape, generator=g)
    return value + 1 + torch.randint(0, 3, value.shape, generator=g)


def _inputs(batch: tuple[int, ...], hidden: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    td = observations(batch, SIZE, g)
    td.update(privileged(batch, g))
    is_init = torch.rand(*batch, 1, generator=g) < 0.3
    if len(batch) == 2:
        is_init[:, 0] = True
    td.set(keys.IS_INIT, is_init)
    td.update(recurrent_state(batch, 2, hidden, g))
    return td


def _logits_and_value(net, td: TensorDict, recurrent: bool) -> tuple[torch.Tensor, torch.Tensor]:
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC), set_recurrent_mode(recurrent):
        out = net.policy(td.clone())
        value = net.value(td.clone())[keys.STATE_VALUE]
    return out[keys.LOGITS], value


def test_every_privileged_key_is_covered():
    names = {k[1] for k in privileged_keys()}
    td = privileged((2,), torch.Generator().manual_seed(0))
    assert names == {k[1] for k in td.keys(include_nested=True, leaves_only=True)}
    assert len(names) >= 18


@pytest.mark.parametrize("variant", ["tiny", "falcon_mini"])
@pytest.mark.parametrize("batch", [(4,), (2, 5)], ids=["step", "sequence"])
def test_privileged_keys_do_not_change_logits(variant, batch):
    torch.manual_seed(0)
    net = build_policy(observation_spec(SIZE), action_spec(), variant)
    td = _inputs(batch, net.variant.hidden_size, seed=1)
    recurrent = len(batch) == 2
    ref_logits, ref_value = _logits_and_value(net, td, recurrent)
    g = torch.Generator().manual_seed(2)
    everything = td.clone()
    for key in privileged_keys():
        one = td.clone()
        one.set(key, _perturb(td.get(key), g))
        everything.set(key, _perturb(td.get(key), g))
        logits, value = _logits_and_value(net, one, recurrent)
        assert torch.equal(logits, ref_logits), f"changing {key} changed the logits"
        assert torch.equal(value, ref_value), f"changing {key} changed the value"
    logits, _ = _logits_and_value(net, everything, recurrent)
    assert torch.equal(logits, ref_logits)
    # the same td without any privileged entry gives the same logits too
    logits, _ = _logits_and_value(net, td.exclude(keys.PRIVILEGED), recurrent)
    assert torch.equal(logits, ref_logits)
    # control: the test can fail - an observation change does move the logits
    seen = td.clone()
    seen.set(keys.POINTGOAL, _perturb(td.get(keys.POINTGOAL), g))
    assert not torch.allclose(_logits_and_value(net, seen, recurrent)[0], ref_logits)


def test_policy_in_keys_hold_no_privileged_key():
    net = build_policy(observation_spec(SIZE), action_spec(), "tiny")
    for module in (net.policy, net.value, net.trunk):
        for key in module.in_keys:
            assert not (isinstance(key, tuple) and key[0] == keys.PRIVILEGED) and key != keys.PRIVILEGED
