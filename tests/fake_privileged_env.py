"""TEST FIXTURE: a tiny batched EnvBase that emits the policy inputs and the privileged keys.

It has no physics: every step draws random human positions, futures, collision
and success flags with the shapes and specs of ``falcon.keys``, so that reward
transforms, recurrent policies and losses can be checked (``check_env_specs``,
rollouts with partial resets) without the real simulator. Not library code.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from falcon import keys


class FakePrivilegedEnv(EnvBase):
    """B sub-environments, M human slots, horizon H, depth images of side ``res``.

    An episode ends (terminated) with probability ``p_done`` per step, or is
    truncated after ``max_steps``; finished rows are reset through ``"_reset"``.
    """

    def __init__(self, num_envs: int = 3, max_humans: int = 4, horizon: int = 3, res: int = 8,
                 max_steps: int = 6, p_done: float = 0.15, seed: int = 0):
        super().__init__(batch_size=torch.Size([num_envs]))
        self.max_humans, self.horizon, self.res = max_humans, horizon, res
        self.max_steps, self.p_done = max_steps, p_done
        B, M, H = num_envs, max_humans, horizon
        bshape = (B,)

        def flag():
            return Binary(n=1, shape=(*bshape, 1), dtype=torch.bool)

        privileged = Composite(
            human_pos=Unbounded(shape=(*bshape, M, 2)),
            human_future=Unbounded(shape=(*bshape, M, H, 2)),
            human_mask=Binary(n=M, shape=(*bshape, M), dtype=torch.bool),
            human_count=Bounded(low=0, high=M, shape=(*bshape, 1), dtype=torch.int64),
            human_dist=Unbounded(shape=(*bshape, M)),
            geodesic_to_goal=Unbounded(shape=(*bshape, 1)),
            geodesic_delta=Unbounded(shape=(*bshape, 1)),
            static_collision=flag(),
            human_collision=flag(),
            success=flag(),
            shape=bshape,
        )
        self.observation_spec = Composite(
            {
                keys.DEPTH: Bounded(low=0.0, high=1.0, shape=(*bshape, 1, res, res)),
                keys.POINTGOAL: Unbounded(shape=(*bshape, 3)),
                keys.PREV_ACTION: Categorical(n=5, shape=bshape, dtype=torch.int64),
                keys.PRIVILEGED: privileged,
            },
            shape=bshape,
        )
        self.action_spec = Categorical(n=4, shape=bshape, dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(*bshape, 1))
        self.done_spec = Composite(
            done=flag(), terminated=flag(), truncated=flag(), shape=bshape
        )
        self._steps = torch.zeros(B, dtype=torch.int64)
        self._rng = torch.Generator().manual_seed(seed)

    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator().manual_seed(0 if seed is None else seed)

    def _draw(self, prev_action: torch.Tensor) -> TensorDict:
        B, M, H, g = self.batch_size[0], self.max_humans, self.horizon, self._rng
        count = torch.randint(0, M + 1, (B, 1), generator=g)
        mask = torch.arange(M).expand(B, M) < count
        pos = torch.where(mask.unsqueeze(-1), torch.randn(B, M, 2, generator=g) * 2.0, 0.0)
        future = pos.unsqueeze(-2) + 0.1 * torch.randn(B, M, H, 2, generator=g).cumsum(-2)
        future = torch.where(mask[..., None, None], future, 0.0)
        privileged = TensorDict(
            human_pos=pos,
            human_future=future,
            human_mask=mask,
            human_count=count,
            human_dist=torch.where(mask, torch.linalg.vector_norm(pos, dim=-1), 0.0),
            geodesic_to_goal=torch.rand(B, 1, generator=g) * 6.0,
            geodesic_delta=(torch.rand(B, 1, generator=g) - 0.6) * 0.25,
            static_collision=torch.rand(B, 1, generator=g) < 0.2,
            human_collision=torch.rand(B, 1, generator=g) < 0.1,
            success=torch.rand(B, 1, generator=g) < 0.05,
            batch_size=[B],
        )
        return TensorDict(
            {
                keys.DEPTH: torch.rand(B, 1, self.res, self.res, generator=g),
                keys.POINTGOAL: torch.randn(B, 3, generator=g),
                keys.PREV_ACTION: prev_action,
                keys.PRIVILEGED: privileged,
            },
            batch_size=[B],
        )

    def _reset(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        B = self.batch_size[0]
        reset = torch.ones(B, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            reset = tensordict.get("_reset").reshape(B)
        self._steps = torch.where(reset, 0, self._steps)
        out = self._draw(torch.zeros(B, dtype=torch.int64))
        out[keys.PRIVILEGED, "geodesic_delta"].zero_()
        for name in ("static_collision", "human_collision", "success"):
            out[keys.PRIVILEGED, name].zero_()
        zero = torch.zeros(B, 1, dtype=torch.bool)
        out.update({"done": zero, "terminated": zero.clone(), "truncated": zero.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        B = self.batch_size[0]
        action = tensordict.get(keys.ACTION)
        self._steps = self._steps + 1
        out = self._draw(action + 1)
        terminated = (torch.rand(B, 1, generator=self._rng) < self.p_done) | out[keys.SUCCESS]
        truncated = (self._steps >= self.max_steps).unsqueeze(-1) & ~terminated
        out.update(
            {
                keys.REWARD: torch.zeros(B, 1),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            }
        )
        return out
