"""TEST HELPER: env specs and tensordicts shaped like ``falcon/keys.py`` for the module tests.

The real env comes from another part of the project with the same keys; these
specs are what it declares for the policy inputs (depth ``Bounded(0, 1, (1, h, w))``,
pointgoal ``Unbounded((3,))``, prev_action ``Categorical(5)``, action ``Categorical(4)``).
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from falcon import keys
from falcon.modules.recurrent_core import RECURRENT_STATE_C, RECURRENT_STATE_H

M, H = 6, 5  # humans, future horizon (SPEC defaults)


@pytest.fixture(scope="module", autouse=True)
def single_thread():
    """One intra-op thread while a module's tests run: on the shared 2-core machine,
    small convs with 2 threads ran ~50x slower under load (thread oversubscription)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def observation_spec(size: int = 64) -> Composite:
    """The policy-input part of the env's observation spec, unbatched."""
    return Composite(
        {
            keys.DEPTH: Bounded(low=0.0, high=1.0, shape=(1, size, size)),
            keys.POINTGOAL: Unbounded(shape=(3,)),
            keys.PREV_ACTION: Categorical(n=5, shape=(), dtype=torch.int64),
        }
    )


def action_spec() -> Categorical:
    """STOP, FORWARD, TURN_LEFT, TURN_RIGHT."""
    return Categorical(n=4, shape=(), dtype=torch.int64)


def observations(batch: tuple[int, ...], size: int, generator: torch.Generator) -> TensorDict:
    """Random policy inputs with batch dims ``batch``."""
    g = generator
    return TensorDict(
        {
            keys.DEPTH: torch.rand(*batch, 1, size, size, generator=g),
            keys.POINTGOAL: torch.randn(*batch, 3, generator=g),
            keys.PREV_ACTION: torch.randint(0, 5, batch, generator=g),
        },
        batch_size=batch,
    )


def privileged(batch: tuple[int, ...], generator: torch.Generator) -> TensorDict:
    """Every privileged key of ``falcon/keys.py`` with its documented shape and dtype."""
    g = generator
    count = torch.randint(0, M + 1, (*batch, 1), generator=g)
    mask = torch.arange(M).expand(*batch, M) < count
    fields = {
        keys.HUMAN_POS: torch.randn(*batch, M, 2, generator=g),
        keys.HUMAN_VEL: torch.randn(*batch, M, 2, generator=g),
        keys.HUMAN_FUTURE: torch.randn(*batch, M, H, 2, generator=g),
        keys.HUMAN_MASK: mask,
        keys.HUMAN_COUNT: count,
        keys.HUMAN_DIST: torch.rand(*batch, M, generator=g) * 5,
        keys.HUMAN_POS_WORLD: torch.randn(*batch, M, 2, generator=g),
        keys.HUMAN_VEL_WORLD: torch.randn(*batch, M, 2, generator=g),
        keys.GEODESIC_TO_GOAL: torch.rand(*batch, 1, generator=g) * 10,
        keys.GEODESIC_DELTA: torch.randn(*batch, 1, generator=g),
        keys.DIST_TO_GOAL: torch.rand(*batch, 1, generator=g) * 10,
        keys.STATIC_COLLISION: torch.rand(*batch, 1, generator=g) < 0.5,
        keys.HUMAN_COLLISION: torch.rand(*batch, 1, generator=g) < 0.5,
        keys.SUCCESS: torch.rand(*batch, 1, generator=g) < 0.5,
        keys.ROBOT_POSE: torch.randn(*batch, 3, generator=g),
        keys.GOAL_WORLD: torch.randn(*batch, 2, generator=g),
        keys.SCENE_INDEX: torch.randint(0, 10, (*batch, 1), generator=g),
        keys.EPISODE_INDEX: torch.randint(0, 100, (*batch, 1), generator=g),
    }
    td = TensorDict({}, batch_size=batch)
    for key, value in fields.items():
        td.set(key, value)
    return td


def privileged_keys() -> list[tuple[str, str]]:
    """Every key constant of ``falcon.keys`` under ``PRIVILEGED``."""
    return sorted(
        v for v in vars(keys).values() if isinstance(v, tuple) and len(v) == 2 and v[0] == keys.PRIVILEGED
    )


def recurrent_state(batch: tuple[int, ...], layers: int, hidden: int, generator: torch.Generator) -> dict:
    """Random (non-zero) LSTM input states, as a collector would store them mid-episode."""
    return {
        RECURRENT_STATE_H: torch.randn(*batch, layers, hidden, generator=generator) * 0.5,
        RECURRENT_STATE_C: torch.randn(*batch, layers, hidden, generator=generator) * 0.5,
    }
