"""Partial resets must not rewrite the ``"next"`` entries of the step that ended an episode.

TorchRL's partial reset merges the new episode's values into the root tensordict
in place (``_update_during_reset``); the ``"next"`` data of the finishing step
must keep the old episode's values (what reward terms, metrics and aux targets read).
"""

from __future__ import annotations

import torch
from torchrl.collectors import Collector

from falcon import keys
from falcon.envs.config import EnvConfig
from falcon.envs.make_env import make_env, make_world


def _env(tmp_path):
    cfg = EnvConfig(num_envs=4, resolution=16, split="val", max_steps=7, data_dir=str(tmp_path),
                    extra={"num_scenes": 1, "episodes_per_scene": 6})
    return make_env(cfg, seed=0, world=make_world(cfg))


def test_next_keeps_the_finished_episode(tmp_path):
    env = _env(tmp_path)
    td = env.reset()
    seen_done = 0
    for _ in range(30):
        td["action"] = torch.full((4,), 1)
        before = env.base_env.sim.episode_index.copy()
        out, td = env.step_and_maybe_reset(td)
        done = out["next", "done"].squeeze(-1)
        for i in done.nonzero().flatten().tolist():
            seen_done += 1
            assert out["next", keys.EPISODE_INDEX][i].item() == before[i]
            assert out["next", keys.EPISODE_METRICS, "episode_index"][i].item() == before[i]
            assert out["next", keys.PRIVILEGED, "human_count"][i].item() == out["next", keys.HUMAN_MASK][i].sum().item()
            assert bool(out["next", "truncated"][i].item())
    assert seen_done >= 4


def test_collector_batch_keeps_done_steps(tmp_path):
    env = _env(tmp_path)

    from tensordict.nn import TensorDictModule

    policy = TensorDictModule(lambda pg: torch.ones(pg.shape[:-1], dtype=torch.int64), in_keys=[keys.POINTGOAL],
                              out_keys=[keys.ACTION])
    collector = Collector(env, policy, frames_per_batch=4 * 14, total_frames=4 * 14,
                          auto_register_policy_transforms=True)
    batch = next(iter(collector))
    collector.shutdown()
    done = batch["next", "done"].squeeze(-1)
    assert done.sum() >= 4
    # at a done step t, the next step's root is a new episode: its index comes from the reset
    nxt_idx = batch["next", keys.EPISODE_INDEX].squeeze(-1)
    root_idx = batch[keys.EPISODE_INDEX].squeeze(-1)
    steps_in_episode = batch["next", keys.EPISODE_METRICS, "num_steps"].squeeze(-1)
    # every done step ends after max_steps forward steps of one episode
    assert torch.all(steps_in_episode[done] == 7)
    # within an episode, next and root agree on the episode index
    assert torch.equal(nxt_idx[~done], root_idx[~done])


def test_terminal_frame_is_skipped_unless_asked(tmp_path):
    """STOP ends the episode: its last frame is not rendered by default (nothing reads it), and is with render_terminal."""
    for render_terminal in (False, True):
        cfg = EnvConfig(num_envs=2, resolution=16, split="val", data_dir=str(tmp_path), render_terminal=render_terminal,
                        extra={"num_scenes": 1, "episodes_per_scene": 6})
        env = make_env(cfg, seed=0, world=make_world(cfg))
        sim = env.base_env.sim
        td = env.reset()
        td["action"] = torch.tensor([3, 3])  # turn right: a new view in both
        td = env.step(td)["next"]
        before = td[keys.DEPTH].clone()
        td["action"] = torch.tensor([0, 3])  # env 0 stops (terminated), env 1 turns again
        out = env.step(td)["next"]
        assert bool(out["terminated"][0]) and not bool(out["terminated"][1])
        assert not torch.equal(out[keys.DEPTH][1], before[1])
        fresh = sim.renderer.render(sim.scene_index[:1], sim.pose[:1], sim._floor_z[sim.scene_index[:1]],
                                    sim.crowd.positions[:1], sim.crowd.mask[:1])
        if render_terminal:
            assert torch.allclose(out[keys.DEPTH][0, 0], torch.from_numpy(fresh[0]))
        else:
            assert torch.equal(out[keys.DEPTH][0], before[0])
