"""The batched SocialNav env (issue 4): specs, partial resets, seeding, observations, termination, metrics, depth.

Real simulator throughout: the tiny built-in dataset (``env_fixtures.tiny_world``)
for batches of real scenes, and an empty walled room with hand-made episodes
(``env_fixtures.room_world``) where a situation must be exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from env_fixtures import episode, room_config, room_world, tiny_config
from torchrl.envs.utils import check_env_specs

from falcon import keys
from falcon.envs.make_env import make_base_env, make_env
from falcon.sim.robot import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from falcon.errors import FalconInputError


def _actions(*values) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.int64)


def _step(env, td, actions):
    """One env.step; returns the step's output (the ``"next"`` entry)."""
    td = td.clone()
    td[keys.ACTION] = actions
    return env.step(td)["next"]


def _np(td, key) -> np.ndarray:
    return td.get(key).detach().cpu().numpy()


def _to_robot(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points ``(B, ..., 2)`` into robot frames given poses ``(B, 3)``: rotate by -yaw (x forward, y left)."""
    shape = (len(pose),) + (1,) * (xy.ndim - 2)
    rel = xy - pose[:, :2].reshape(shape + (2,))
    c, s = np.cos(pose[:, 2]).reshape(shape), np.sin(pose[:, 2]).reshape(shape)
    return np.stack([c * rel[..., 0] + s * rel[..., 1], c * rel[..., 1] - s * rel[..., 0]], axis=-1)


# --- specs -----------------------------------------------------------------------------
@pytest.mark.parametrize("num_envs", [1, 8])
@pytest.mark.parametrize("with_rewards", [False, True], ids=["base", "reward-stack"])
def test_check_env_specs(tiny_world, tiny_data_dir, num_envs, with_rewards):
    cfg = tiny_config(tiny_data_dir, num_envs=num_envs)
    env = make_env(cfg, world=tiny_world) if with_rewards else make_base_env(cfg, world=tiny_world)
    check_env_specs(env, seed=0)
    assert env.batch_size == torch.Size([num_envs])
    td = env.rollout(6, break_when_any_done=False)
    assert td["next", keys.DEPTH].shape == (num_envs, 6, 1, 16, 16)


def test_privileged_keys_never_collide_with_observations(tiny_world, tiny_data_dir):
    env = make_env(tiny_config(tiny_data_dir, num_envs=2), world=tiny_world)
    spec = env.base_env.observation_spec
    top = {k for k in spec.keys() if not isinstance(spec[k], type(spec))}
    assert top == set(keys.OBSERVATION_KEYS)  # every other entry is nested (privileged, episode_metrics)
    privileged = {k if isinstance(k, str) else k[-1] for k in spec[keys.PRIVILEGED].keys(True, True)}
    assert not privileged & set(keys.OBSERVATION_KEYS)
    # keys.py is the contract: every privileged key and metric it names is in the env's spec.
    for name in dir(keys):
        value = getattr(keys, name)
        if isinstance(value, tuple) and value and value[0] == keys.PRIVILEGED:
            assert value in spec.keys(True, True), value
    assert set(spec[keys.EPISODE_METRICS].keys()) == set(keys.METRIC_NAMES)
    # The full stack adds only its own nested entries and is_init next to the policy inputs.
    full = env.observation_spec
    leaves = {k for k in full.keys() if not isinstance(full[k], type(full))}
    assert leaves - set(keys.OBSERVATION_KEYS) <= {keys.IS_INIT, keys.EPISODE_REWARD}


# --- resets and seeding --------------------------------------------------------------------
def test_partial_reset_only_resets_the_masked_envs(tiny_world, tiny_data_dir):
    env = make_base_env(tiny_config(tiny_data_dir, num_envs=4), world=tiny_world, seed=3)
    sim = env.sim
    td = env.reset()
    for actions in ([TURN_LEFT] * 4, [FORWARD, TURN_RIGHT, FORWARD, TURN_LEFT], [TURN_LEFT] * 4):
        td = _step(env, td, _actions(*actions))
    pose, steps, humans = sim.pose.copy(), sim.steps.copy(), sim.crowd.positions.copy()
    episode_index = sim.episode_index.copy()
    assert (steps == 3).all()

    mask = torch.tensor([True, False, False, True])
    td.set("_reset", mask.unsqueeze(-1))  # as a collector does: the current state plus the mask
    out = env.reset(td)
    reset, kept = np.flatnonzero(mask.numpy()), np.flatnonzero(~mask.numpy())
    assert (sim.steps[reset] == 0).all() and (sim.steps[kept] == 3).all()
    np.testing.assert_array_equal(sim.pose[kept], pose[kept])
    np.testing.assert_array_equal(sim.crowd.positions[kept], humans[kept])
    np.testing.assert_array_equal(sim.episode_index[kept], episode_index[kept])
    for i in reset:  # a fresh episode: at its start pose
        ep = env.episodes[sim.episode_index[i]]
        np.testing.assert_allclose(sim.pose[i], [*ep.start, ep.start_yaw])
    np.testing.assert_allclose(_np(out, keys.ROBOT_POSE), sim.pose, atol=1e-5)
    prev = _np(out, keys.PREV_ACTION)
    assert (prev[reset] == 0).all() and (prev[kept] == TURN_LEFT + 1).all()
    num_steps = _np(out, (keys.EPISODE_METRICS, "num_steps"))[:, 0]
    np.testing.assert_array_equal(num_steps, [0, 3, 3, 0])


def _seeded_rollout(env, seed: int, steps: int = 25):
    """Steps through ``step_and_maybe_reset`` with actions from a seeded generator."""
    env.set_seed(seed)
    gen = torch.Generator().manual_seed(1234)
    td = env.reset()
    frames = []
    for _ in range(steps):
        td[keys.ACTION] = torch.randint(0, 4, env.batch_size, generator=gen)
        full, td = env.step_and_maybe_reset(td)
        frames.append(full.clone())
    return torch.stack(frames)


def test_same_seed_gives_identical_rollouts(tiny_world, tiny_data_dir):
    cfg = tiny_config(tiny_data_dir, num_envs=4)
    env_a, env_b = make_env(cfg, world=tiny_world, seed=7), make_env(cfg, world=tiny_world, seed=7)
    a = _seeded_rollout(env_a, 7)
    assert (a == _seeded_rollout(env_b, 7)).all()
    assert a["next", "done"].any()  # the rollout went through resets
    assert (a == _seeded_rollout(env_a, 7)).all()  # set_seed restarts the same env identically
    other = _seeded_rollout(env_b, 8)
    assert not (other[keys.EPISODE_INDEX] == a[keys.EPISODE_INDEX]).all()


def test_episode_reward_totals_survive_partial_resets(tiny_world, tiny_data_dir):
    env = make_env(tiny_config(tiny_data_dir, num_envs=8), world=tiny_world, seed=5)
    td = env.rollout(40, break_when_any_done=False)
    reward = td["next", keys.REWARD][..., 0].numpy().astype(np.float64)
    total = td["next", keys.EPISODE_REWARD][..., 0].numpy()
    done = td["next", "done"][..., 0].numpy()
    assert done.any() and not done.all()
    running = np.zeros(8)
    for t in range(40):
        running += reward[:, t]
        np.testing.assert_allclose(total[:, t], running, atol=1e-4)
        running[done[:, t]] = 0.0


def test_geodesic_fields_evicted_from_the_pool_are_recomputed(tiny_world, tiny_data_dir):
    # no room for the fields: the pool keeps B + 1 = 3 rows for 2 envs and 8 episodes, an LRU filled when drawn
    env = make_base_env(tiny_config(tiny_data_dir, num_envs=2, episode_cache_mib=0), world=tiny_world, seed=0)
    sim = env.sim
    assert not sim.episode_cache.all_fit and len(sim.episode_cache.pool) == 3
    gen = np.random.default_rng(0)
    seen = set()
    for _ in range(12):
        sim.reset(gen.random(2) < 0.7)
        seen |= set(sim.episode_index.tolist())
        sim.step(gen.integers(1, 4, size=2))
        for i in range(2):
            grid = env.navgrids[sim.scene_index[i]]
            expected = grid.geodesic_distance(grid.geodesic_field(sim.goal[i]), sim.pose[i, :2])
            assert sim.geodesic[i] == pytest.approx(expected, abs=1e-9)
    assert len(seen) > 3  # more episodes than rows: fields were evicted and recomputed


# --- observations ----------------------------------------------------------------------------
def test_observations_match_privileged_state(tiny_world, tiny_data_dir):
    env = make_base_env(tiny_config(tiny_data_dir, num_envs=8, max_humans=6), world=tiny_world, seed=1)
    sim, h = env.sim, env.sim.horizon
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for t in range(12):
        if t:
            action = torch.randint(1, 4, (8,), generator=gen)
            td = _step(env, td, action)
            np.testing.assert_array_equal(_np(td, keys.PREV_ACTION), action.numpy() + 1)
        else:
            assert (_np(td, keys.PREV_ACTION) == 0).all()
        pose, goal = _np(td, keys.ROBOT_POSE).astype(np.float64), _np(td, keys.GOAL_WORLD).astype(np.float64)
        np.testing.assert_allclose(pose, sim.pose, atol=1e-5)
        # pointgoal = [d, cos θ, sin θ] of the goal in the robot frame
        rel = _to_robot(goal, pose)
        d = np.linalg.norm(rel, axis=-1)
        pg = _np(td, keys.POINTGOAL)
        np.testing.assert_allclose(pg[:, 0], d, atol=1e-4)
        np.testing.assert_allclose(pg[:, 1:], rel / d[:, None], atol=1e-4)
        np.testing.assert_allclose(_np(td, keys.DIST_TO_GOAL)[:, 0], np.linalg.norm(goal - pose[:, :2], axis=-1),
                                   atol=1e-4)
        # humans in the robot frame are the world positions rotated; absent slots read zero
        mask = _np(td, keys.HUMAN_MASK)
        world = _np(td, keys.HUMAN_POS_WORLD).astype(np.float64)
        expected = np.where(mask[..., None], _to_robot(world, pose), 0.0)
        np.testing.assert_allclose(_np(td, keys.HUMAN_POS), expected, atol=1e-4)
        vel = _np(td, keys.HUMAN_VEL_WORLD).astype(np.float64)
        np.testing.assert_allclose(_np(td, keys.HUMAN_VEL), _to_robot(vel + pose[:, None, :2], pose), atol=1e-4)
        future = np.where(mask[..., None, None], _to_robot(sim.crowd.futures(h, sim.cfg.dt), pose), 0.0)
        assert _np(td, keys.HUMAN_FUTURE).shape == (8, 6, h, 2)
        np.testing.assert_allclose(_np(td, keys.HUMAN_FUTURE), future, atol=1e-4)
        dist = np.linalg.norm(world - pose[:, None, :2], axis=-1)
        np.testing.assert_allclose(_np(td, keys.HUMAN_DIST)[mask], dist[mask], atol=1e-4)
        # mask and count agree with each other and with the episodes
        num = np.array([env.episodes[i].human_num for i in _np(td, keys.EPISODE_INDEX)[:, 0]])
        np.testing.assert_array_equal(mask, np.arange(6)[None] < num[:, None])
        np.testing.assert_array_equal(_np(td, keys.HUMAN_COUNT)[:, 0], mask.sum(-1))
        # geodesic distance from an independent field of the episode's goal
        for i in range(8):
            grid = env.navgrids[int(_np(td, keys.SCENE_INDEX)[i, 0])]
            geo = grid.geodesic_distance(grid.geodesic_field(sim.goal[i]), sim.pose[i, :2])
            assert _np(td, keys.GEODESIC_TO_GOAL)[i, 0] == pytest.approx(geo, abs=1e-4)
        depth = _np(td, keys.DEPTH)
        assert depth.shape == (8, 1, 16, 16) and depth.min() >= 0.0 and depth.max() <= 1.0


def test_no_humans_config_gives_zero_humans(tiny_world, tiny_data_dir):
    env = make_env(tiny_config(tiny_data_dir, num_envs=8, humans=False), world=tiny_world)
    td = env.rollout(5, break_when_any_done=False)
    assert (td["next", keys.HUMAN_COUNT] == 0).all() and not td["next", keys.HUMAN_MASK].any()
    assert (td["next", keys.HUMAN_POS] == 0).all() and (td["next", keys.HUMAN_FUTURE] == 0).all()
    assert (td["next", keys.EPISODE_METRICS, "psc"] == 1).all()


# --- termination ---------------------------------------------------------------------------
def test_stop_terminates_and_success_follows_the_geodesic(tiny_world, tiny_data_dir):
    env = make_env(tiny_config(tiny_data_dir, num_envs=8), world=tiny_world, seed=2)
    td = env.rollout(40, break_when_any_done=False)
    nxt = td["next"]
    stop = td[keys.ACTION] == STOP
    assert stop.any()
    assert (nxt["terminated"][..., 0][stop]).all() and not (nxt["truncated"][..., 0][stop]).any()
    success = nxt[keys.SUCCESS][..., 0]
    assert (success == (stop & (nxt[keys.GEODESIC_TO_GOAL][..., 0] < 0.2))).all()
    # the metrics of an ended episode are written at its done step
    done = nxt["done"][..., 0]
    assert (nxt[keys.EPISODE_METRICS, "success"][..., 0][done] == success[done].float()).all()


@pytest.mark.parametrize("offset, succeeds", [(0.1, True), (0.4, False)])
def test_success_only_within_the_success_distance(offset, succeeds):
    env = make_base_env(room_config(), world=room_world([episode((2.0, 3.0), (2.0 + offset, 3.0))]))
    out = _step(env, env.reset(), _actions(STOP))
    assert out["terminated"].item() and out["done"].item() and not out["truncated"].item()
    assert out[keys.GEODESIC_TO_GOAL].item() == pytest.approx(offset, abs=0.05)
    assert out[keys.SUCCESS].item() is succeeds
    assert out[keys.EPISODE_METRICS, "success"].item() == float(succeeds)


def test_max_steps_truncates():
    env = make_base_env(room_config(max_steps=5), world=room_world([episode((2.0, 3.0), (6.0, 3.0))]))
    td = env.reset()
    for t in range(1, 6):
        td = _step(env, td, _actions(TURN_LEFT))
        assert td["done"].item() is (t == 5)
    assert td["truncated"].item() and not td["terminated"].item()
    assert td[keys.EPISODE_METRICS, "num_steps"].item() == 5 and td[keys.EPISODE_METRICS, "success"].item() == 0


def _walk_into_robot_world():
    """The robot turns in place at (2, 3); one human walks from (6, 3) straight through it."""
    return room_world([episode((2.0, 3.0), (6.0, 1.0), humans=[[(6.0, 3.0), (1.0, 3.0), (1.0, 1.0)]], speeds=[1.0])])


@pytest.mark.parametrize("end_on_collision", [True, False])
def test_human_collision(end_on_collision):
    env = make_base_env(room_config(end_on_human_collision=end_on_collision, max_steps=40), world=_walk_into_robot_world())
    td = env.reset()
    hit_at = None
    for t in range(1, 41):
        td = _step(env, td, _actions(TURN_LEFT))
        if td[keys.HUMAN_COLLISION].item() and hit_at is None:
            hit_at = t
            assert td["terminated"].item() is end_on_collision
            assert td[keys.HUMAN_DIST].min().item() < 0.25 + 0.3 + 0.25  # within a step of contact
            assert not td[keys.SUCCESS].item()
        if td["done"].item():
            break
    # 3.45 m to close at 1 m/s: contact after about 14 steps of 0.25 s
    assert hit_at is not None and 12 <= hit_at <= 16
    assert td[keys.EPISODE_METRICS, "h_coll"].item() == 1.0
    assert td[keys.EPISODE_METRICS, "psc"].item() < 1.0
    if end_on_collision:
        assert t == hit_at
    else:
        assert t == 40 and td["truncated"].item()


# --- metrics --------------------------------------------------------------------------------
def _drive(env, actions):
    td = env.reset()
    for k, a in enumerate(actions):
        td = _step(env, td, _actions(a))
        assert td["done"].item() is (k == len(actions) - 1)
    return td[keys.EPISODE_METRICS]


def test_straight_run_to_the_goal_scores_the_optimum():
    env = make_base_env(room_config(), world=room_world([episode((1.0, 3.0), (4.0, 3.0))]))
    m = _drive(env, [FORWARD] * 12 + [STOP])
    assert m["success"].item() == 1.0 and m["h_coll"].item() == 0.0 and m["psc"].item() == 1.0
    assert m["path_length"].item() == pytest.approx(3.0, abs=1e-5)
    assert m["num_steps"].item() == 13
    geo = env.sim.metrics.shortest_path[0]
    assert 0.98 <= m["spl"].item() <= 1.0
    assert m["stl"].item() == pytest.approx(geo / (13 * 0.25), abs=1e-5)  # 12 forward steps and the STOP: T = 13 dt
    assert m["episode_index"].item() == 0


def test_detour_lowers_spl_and_stl():
    env = make_base_env(room_config(), world=room_world([episode((3.0, 3.0), (4.0, 3.0))]))
    about = [TURN_LEFT] * 18  # 180 degrees
    m = _drive(env, about + [FORWARD] * 2 + about + [FORWARD] * 6 + [STOP])
    assert m["success"].item() == 1.0
    assert m["path_length"].item() == pytest.approx(2.0, abs=1e-5)
    geo = env.sim.metrics.shortest_path[0]
    assert geo == pytest.approx(1.0, abs=0.05)
    assert m["spl"].item() == pytest.approx(geo / 2.0, abs=1e-5)
    assert m["stl"].item() == pytest.approx(geo / (45 * 0.25), abs=1e-5)  # every step counted, the STOP included


# --- depth -------------------------------------------------------------------------------------
def test_depth_shows_a_human_in_front():
    # A (nearly) standing human 2 m ahead of the camera; the far wall is 7 m ahead.
    world = room_world([episode((1.0, 3.0), (6.0, 1.0), humans=[[(3.0, 3.0), (3.5, 3.0), (4.0, 3.0)]], speeds=[1e-3])])
    with_humans = _np(make_base_env(room_config(), world=world).reset(), keys.DEPTH)[0, 0]
    without = _np(make_base_env(room_config(humans=False), world=world).reset(), keys.DEPTH)[0, 0]
    n = 16
    np.testing.assert_allclose(without[n // 2, 5:11], 0.7, atol=1e-5)  # (the side walls fill the outer columns)
    for col in (n // 2 - 1, n // 2):
        # z-depth where the column's ray (1, lateral) meets the circle of radius 0.3 around (3, 3)
        lateral = -(col + 0.5 - n / 2) / (n / 2)
        a, half_b, c = 1 + lateral**2, -2.0, 4.0 - 0.09
        t = (-half_b - math.sqrt(half_b**2 - a * c)) / a
        assert with_humans[n // 2, col] == pytest.approx(t / 10.0, abs=1e-4)
    # columns well to the side do not see the human
    np.testing.assert_array_equal(with_humans[:, :3], without[:, :3])
    np.testing.assert_array_equal(with_humans[:, -3:], without[:, -3:])


def test_bad_config_is_one_clear_error():
    with pytest.raises(FalconInputError, match="env_reward"):
        make_env(room_config(env_reward="pointnav"), world=room_world([episode((1.0, 3.0), (4.0, 3.0))]))
    with pytest.raises(FalconInputError, match="resolution"):
        room_config(resolution=4)
