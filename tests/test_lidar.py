"""The planar lidar (issue 21): analytic geometry, range, noise, specs, the gym view, config errors, the default unchanged.

Geometry is checked against closed forms: a wall at distance ``d`` reads
``d / cos(φ)`` on the beams at ``φ`` from its normal, a human's circle of radius
``r`` at distance ``d`` covers exactly the beams within ``asin(r / d)`` of its
bearing, at range ``d cos α - sqrt(r² - d² sin² α)``.
"""

from __future__ import annotations

import math
import pickle

import gymnasium
import numpy as np
import pytest
import torch
from env_fixtures import TINY_EXTRA, episode, room_config, room_world, tiny_config
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

import falcon.envs  # noqa: F401  (registers falcon/SocialNav-v0)
from falcon import keys
from falcon.cli.hydra_errors import check_command_line
from falcon.cli.train import CONF_PACKAGE
from falcon.envs.config import EnvConfig
from falcon.envs.gym_env import ENV_ID
from falcon.envs.make_env import make_base_env, make_env
from falcon.errors import FalconInputError
from falcon.sim.camera.depth import DepthRenderer
from falcon.sim.camera.lidar import LidarScanner
from falcon.sim.robot import STOP, TURN_LEFT
from falcon.sim.scenes.boxes import boxes_mesh
from falcon.trainer.config import register_configs

RAY_PRECISION = 1e-4  # metres: embree casts in float32 (~1e-6 relative) over at most 10 m


def box(lo, hi):
    return boxes_mesh(np.array([lo], float), np.array([hi], float))


def beam_angles(n: int) -> np.ndarray:
    return 2 * np.pi * np.arange(n) / n


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def scan_one(scanner, pose, humans=None, floor_z=0.0, scene=0):
    h = None if humans is None else np.asarray(humans, float).reshape(1, -1, 2)
    return scanner.scan(np.array([scene]), np.array([pose], float), np.array([floor_z]), h, None)[0]


# --- geometry --------------------------------------------------------------------------------
@pytest.mark.parametrize("d", [0.6, 3.7, 9.2])
@pytest.mark.parametrize("yaw", [0.0, 2.0])
def test_a_wall_at_distance_d_reads_d_over_cos_on_the_facing_beams(d, yaw):
    # the wall's face is d ahead of the robot, whichever way it faces: the plane x' = d of the robot frame
    c, s = math.cos(yaw), math.sin(yaw)
    wall = box((d, -60.0, -1.0), (d + 0.3, 60.0, 3.0))
    wall.apply_transform(np.array([[c, -s, 0, 1.0], [s, c, 0, -2.0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    scanner = LidarScanner([wall], beams=360, max_range=10.0, num_threads=1)
    reading = scan_one(scanner, (1.0, -2.0, yaw)) * 10.0
    phi = wrap(beam_angles(360))
    facing = np.abs(phi) < math.acos(d / 10.0) - 1e-3  # beams whose wall hit lies within range
    assert abs(reading[0] - d) < RAY_PRECISION
    np.testing.assert_allclose(reading[facing], d / np.cos(phi[facing]), atol=RAY_PRECISION, rtol=0)
    assert np.all(reading[~facing & (np.abs(phi) > math.acos(d / 10.0) + 1e-3)] == 10.0)  # beyond range or away


def test_the_scan_plane_at_the_default_height_sees_the_lowest_furniture_and_not_lower():
    height = EnvConfig().lidar_height
    lowest_top = 0.25  # m, the lowest furniture of the built-in scenes (ottomans)
    assert 0.1 < height < lowest_top  # above the 0.1 m the navigation grid ignores
    floor = box((-20, -20, -0.1), (20, 20, 0.0))
    ottoman = box((2.0, -0.3, 0.0), (2.5, 0.3, lowest_top))  # ahead, at 2 m
    kerb = box((-0.3, 1.5, 0.0), (0.3, 2.0, height - 0.05))  # left, lower than the scan plane
    scanner = LidarScanner([floor + ottoman + kerb], beams=4, height=height, num_threads=1)
    reading = scan_one(scanner, (0.0, 0.0, 0.0)) * scanner.max_range
    assert abs(reading[0] - 2.0) < RAY_PRECISION  # the ottoman
    assert reading[1] == scanner.max_range and reading[2] == reading[3] == scanner.max_range  # kerb and floor unseen
    raised = scan_one(scanner, (0.0, 0.0, 0.0), floor_z=0.5) * scanner.max_range  # the plane rides on floor_z
    assert np.all(raised == scanner.max_range)


@pytest.mark.parametrize("d, bearing_deg, yaw", [(3.0, 30.5, 0.0), (1.2, -100.3, 0.7), (6.5, 179.0, -2.5)])
def test_a_human_covers_exactly_the_beams_within_asin_r_over_d_of_its_bearing(d, bearing_deg, yaw):
    far = box((-30, -30, -0.2), (-29, -29, -0.1))  # under the floor: a mesh the beams never meet
    scanner = LidarScanner([far], beams=360, max_range=10.0, num_threads=1)
    r = scanner.human_radius
    robot = np.array([2.0, -1.0])
    world_bearing = yaw + math.radians(bearing_deg)
    human = robot + d * np.array([math.cos(world_bearing), math.sin(world_bearing)])
    reading = scan_one(scanner, (*robot, yaw), humans=[human]) * 10.0
    alpha = wrap(beam_angles(360) - math.radians(bearing_deg))
    half = math.asin(r / d)
    assert np.min(np.abs(np.abs(alpha) - half)) > 1e-3  # (no beam grazes the edge: the prediction is exact)
    covered = np.abs(alpha) < half
    assert set(np.flatnonzero(reading < 10.0)) == set(np.flatnonzero(covered))
    lo, hi = bearing_deg - math.degrees(half), bearing_deg + math.degrees(half)  # 1° beams: the whole degrees between
    assert covered.sum() == math.floor(hi) - math.ceil(lo) + 1
    expected = d * np.cos(alpha[covered]) - np.sqrt(r * r - (d * np.sin(alpha[covered])) ** 2)
    np.testing.assert_allclose(reading[covered], expected, atol=RAY_PRECISION, rtol=0)


def test_a_human_hides_the_wall_behind_it_and_is_unseen_above_its_head():
    wall = box((5.0, -10.0, 0.0), (5.2, 10.0, 3.0))
    low = LidarScanner([wall], beams=8, num_threads=1)
    reading = scan_one(low, (0.0, 0.0, 0.0), humans=[(2.0, 0.0)]) * 10.0
    assert abs(reading[0] - (2.0 - low.human_radius)) < RAY_PRECISION
    high = LidarScanner([wall], beams=8, height=low.human_height + 0.1, num_threads=1)
    assert abs(scan_one(high, (0.0, 0.0, 0.0), humans=[(2.0, 0.0)])[0] * 10.0 - 5.0) < RAY_PRECISION


def test_beams_beyond_the_range_read_exactly_the_maximum():
    wall = box((3.0, -10.0, 0.0), (3.2, 10.0, 3.0))
    short = LidarScanner([wall], beams=4, max_range=2.0, num_threads=1)
    assert np.all(scan_one(short, (0.0, 0.0, 0.0)) == 1.0)
    assert abs(scan_one(short, (1.5, 0.0, 0.0))[0] - 0.75) < RAY_PRECISION  # 1.5 m of 2
    # in the env: the nearest wall of the room is 3 m from its centre
    env = make_base_env(room_config(sensors=["lidar"], lidar_range=2.5), world=room_world([episode((4.0, 3.0), (5.0, 3.0))]))
    assert torch.all(env.reset()[keys.LIDAR] == 1.0)
    env = make_base_env(room_config(sensors=["lidar"]), world=room_world([episode((4.0, 3.0), (5.0, 3.0))]))
    lidar = env.reset()[keys.LIDAR][0, 0].numpy() * 10.0
    assert lidar.max() < 10.0 and abs(lidar[0] - 4.0) < RAY_PRECISION and abs(lidar[90] - 3.0) < RAY_PRECISION


def test_the_env_scan_is_the_scanner_s_of_the_robot_and_its_humans():
    world = room_world([episode((1.5, 1.5), (6.5, 4.5), yaw=0.4,
                                humans=[((4.0, 1.0), (4.0, 5.0), (6.0, 2.0)), ((6.0, 5.0), (1.5, 4.5), (2.0, 1.0))])])
    env = make_base_env(room_config(sensors=["lidar"], lidar_beams=90), world=world)
    td = env.reset()
    sim = env.sim
    for _ in range(6):
        assert sim.crowd.mask.sum() == 2
        expected = LidarScanner([world.scenes[0].mesh], beams=90, num_threads=1).scan(
            sim.scene_index, sim.pose, sim._floor_z[sim.scene_index], sim.crowd.positions, sim.crowd.mask)
        np.testing.assert_array_equal(td[keys.LIDAR][:, 0].numpy(), expected)
        td = env.step(td.set(keys.ACTION, torch.tensor([TURN_LEFT])))["next"]
        assert not sim.terminated.any()  # (a terminated episode's last frame is not scanned)


def test_threads_batches_of_several_scenes_and_pickling_give_the_same_scans():
    a = box((3.0, -10.0, 0.0), (3.2, 10.0, 3.0))
    b = box((-2.0, -10.0, 0.0), (-1.8, 10.0, 3.0)) + box((-5, 1.0, 0.0), (5, 1.2, 3.0))
    rng = np.random.default_rng(0)
    scene_index = np.array([0, 0, 1, 1, 1, 0, 1])
    poses = np.column_stack([rng.uniform(-1, 1, (7, 2)), rng.uniform(-3, 3, 7)])
    humans = rng.uniform(-3, 3, (7, 2, 2))
    mask = rng.random((7, 2)) < 0.7
    one = LidarScanner([a, b], beams=64, num_threads=1)
    reference = one.scan(scene_index, poses, np.zeros(7), humans, mask)
    three = LidarScanner([a, b], beams=64, num_threads=3)
    np.testing.assert_array_equal(three.scan(scene_index, poses, np.zeros(7), humans, mask), reference)
    for e in range(7):  # each sub-environment alone: the batch mixes nothing between them
        np.testing.assert_array_equal(one.scan(scene_index[e:e + 1], poses[e:e + 1], np.zeros(1), humans[e:e + 1],
                                               mask[e:e + 1])[0], reference[e])
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(three)).scan(scene_index, poses, np.zeros(7), humans, mask),
                                  reference)
    camera = DepthRenderer([a, b], resolution=8, num_threads=2, backend="embree")
    shared = LidarScanner([a, b], beams=64, share=camera)
    assert shared._caster is camera  # the camera's embree scenes and threads, not a second set
    np.testing.assert_array_equal(shared.scan(scene_index, poses, np.zeros(7), humans, mask), reference)
    three.close()
    camera.close()


# --- noise -----------------------------------------------------------------------------------
def _noise_env(std: float, seed: int = 0, episodes=None):
    episodes = episodes or [episode((4.0, 3.0), (5.0, 3.0))]
    return make_base_env(room_config(sensors=["lidar"], lidar_noise_std=std), world=room_world(episodes), seed=seed)


def _turning_scans(env, steps: int) -> np.ndarray:
    td = env.reset()
    scans = [td[keys.LIDAR].numpy().copy()]
    for _ in range(steps):
        td = env.step(td.set(keys.ACTION, torch.tensor([TURN_LEFT])))["next"]
        scans.append(td[keys.LIDAR].numpy().copy())
    return np.concatenate(scans) * 10.0


def test_noise_has_the_configured_std_and_repeats_with_the_seed():
    exact = _turning_scans(_noise_env(0.0), 20)
    noisy = _turning_scans(_noise_env(0.05), 20)
    error = (noisy - exact).ravel()  # 21 scans x 360 beams, every one a wall 3-5 m away: no clipping
    assert abs(error.std() - 0.05) < 0.003 and abs(error.mean()) < 0.003
    np.testing.assert_array_equal(_turning_scans(_noise_env(0.05), 20), noisy)  # same seed, same noise
    other = _noise_env(0.05, seed=1)
    assert not np.array_equal(_turning_scans(other, 20), noisy)
    other.set_seed(0)  # re-seeding repeats it too
    np.testing.assert_array_equal(_turning_scans(other, 20), noisy)


def test_noise_does_not_change_the_episodes_a_seed_draws():
    episodes = [episode((4.0, 3.0), (5.0, 3.0), episode_id=str(i), yaw=i * 0.5) for i in range(5)]
    drawn = []
    for std in (0.0, 0.2):
        env = make_base_env(room_config(sensors=["lidar"], lidar_noise_std=std, num_envs=2, episode_order="random"),
                            world=room_world(episodes), seed=4)
        td = env.reset()
        picks = []
        for _ in range(8):
            _, td = env.step_and_maybe_reset(td.set(keys.ACTION, torch.tensor([STOP, STOP])))
            picks.append(env.sim.episode_index.copy())
        drawn.append(np.array(picks))
    np.testing.assert_array_equal(drawn[0], drawn[1])


def test_noisy_returns_stay_in_range_and_misses_stay_exactly_the_maximum():
    wall = box((0.05, -10.0, 0.0), (0.2, 10.0, 3.0))  # 5 cm ahead: noise of 0.5 m would go below 0
    scanner = LidarScanner([wall], beams=360, max_range=10.0, noise_std=0.5, num_threads=1)
    scans = np.stack([scanner.scan(np.array([0]), np.zeros((1, 3)), np.zeros(1), None, None,
                                   rng=np.random.default_rng(i))[0] for i in range(20)])
    assert scans.min() >= 0.0 and scans.max() <= 1.0
    behind = np.abs(wrap(beam_angles(360))) > np.pi / 2 + 0.01
    assert np.all(scans[:, behind] == 1.0)
    with pytest.raises(FalconInputError, match="rng"):
        scanner.scan(np.array([0]), np.zeros((1, 3)), np.zeros(1), None, None)


# --- the env and its specs -------------------------------------------------------------------
SENSOR_CHOICES = [["depth"], ["lidar"], ["depth", "lidar"]]


@pytest.mark.parametrize("sensors", SENSOR_CHOICES, ids="+".join)
@pytest.mark.parametrize("with_rewards", [False, True], ids=["base", "reward-stack"])
def test_check_env_specs_for_each_sensor_choice(tiny_world, tiny_data_dir, sensors, with_rewards):
    cfg = tiny_config(tiny_data_dir, num_envs=3, sensors=sensors, lidar_beams=72)
    env = make_env(cfg, world=tiny_world) if with_rewards else make_base_env(cfg, world=tiny_world)
    check_env_specs(env, seed=0)
    spec = env.observation_spec
    assert {k for k in keys.SENSOR_KEYS if k in spec.keys()} == set(sensors)
    td = env.rollout(5, break_when_any_done=False)
    if "lidar" in sensors:
        assert td["next", keys.LIDAR].shape == (3, 5, 1, 72)
        lidar = td["next", keys.LIDAR]
        assert lidar.dtype == torch.float32 and lidar.min() >= 0 and lidar.max() <= 1 and lidar.min() < 1
    env.close()


def test_the_default_is_depth_only_and_unchanged_by_a_lidar_beside_it(tiny_world, tiny_data_dir):
    assert EnvConfig().sensors == [keys.DEPTH]
    base = make_base_env(tiny_config(tiny_data_dir, num_envs=4), world=tiny_world, seed=2)
    both = make_base_env(tiny_config(tiny_data_dir, num_envs=4, sensors=["depth", "lidar"]), world=tiny_world, seed=2)
    assert base.sim.lidar is None and both.sim.lidar is not None
    top = {k for k in base.observation_spec.keys() if not isinstance(base.observation_spec[k], type(base.observation_spec))}
    assert top == set(keys.OBSERVATION_KEYS)
    g = torch.Generator().manual_seed(0)
    td_a, td_b = base.reset(), both.reset()
    # the depth is the camera's own render of the simulator's state, bit for bit
    sim = base.sim
    render = sim.renderer.render(sim.scene_index, sim.pose, sim._floor_z[sim.scene_index], sim.crowd.positions,
                                 sim.crowd.mask)
    assert np.array_equal(td_a[keys.DEPTH][:, 0].numpy(), render)
    for _ in range(25):  # random actions with STOPs: partial resets and their first frames included
        action = torch.randint(0, 4, (4,), generator=g)
        for name, value in td_a.items(include_nested=True, leaves_only=True):
            assert torch.equal(value, td_b[name]), name
        _, td_a = base.step_and_maybe_reset(td_a.set(keys.ACTION, action))
        _, td_b = both.step_and_maybe_reset(td_b.set(keys.ACTION, action))


def test_a_lidar_only_env_renders_no_depth(tiny_world, tiny_data_dir):
    env = make_base_env(tiny_config(tiny_data_dir, num_envs=2, sensors=["lidar"]), world=tiny_world)
    assert env.sim.renderer is None and env.sim.depth is None
    assert keys.DEPTH not in env.reset().keys()
    env.close()
    with pytest.raises(RuntimeError, match="after close"):
        env.reset()


# --- gymnasium -------------------------------------------------------------------------------
@pytest.mark.parametrize("sensors", [["lidar"], ["depth", "lidar"]], ids="+".join)
def test_the_gym_env_takes_sensors_and_exposes_their_space(tiny_world, tiny_data_dir, sensors):
    env = gymnasium.make(ENV_ID, world=tiny_world, split="val", data_dir=str(tiny_data_dir), extra=dict(TINY_EXTRA),
                         resolution=16, renderer_threads=1, sensors=sensors, lidar_beams=90)
    space = env.observation_space
    assert set(space) == {*sensors, "pointgoal", "prev_action"}
    assert space["lidar"].shape == (1, 90) and space["lidar"].low.min() == 0 and space["lidar"].high.max() == 1
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(space) and space.contains(obs)
    obs, *_ = env.step(TURN_LEFT)
    assert space.contains(obs) and obs["lidar"].min() < 1.0
    env.close()


# --- config errors ---------------------------------------------------------------------------
@pytest.mark.parametrize("key, value, words", [
    ("sensors", ["sonar"], ["'sonar'", "'depth', 'lidar'"]),
    ("sensors", "lidar", ["'lidar'", "a non-empty list"]),
    ("sensors", [], ["[]"]),
    ("sensors", ["lidar", "lidar"], ["distinct"]),
    ("lidar_beams", 0, ["0", "an integer in [8, 4096]"]),
    ("lidar_beams", 3.5, ["3.5"]),
    ("lidar_range", -1.0, ["-1.0", "> 0"]),
    ("lidar_height", 0.0, ["0.0", "> 0"]),
    ("lidar_noise_std", -0.1, ["-0.1", ">= 0"]),
    ("lidar_noise_std", float("nan"), ["nan"]),
])
def test_bad_lidar_config_values_give_one_line_naming_the_key(key, value, words):
    with pytest.raises(FalconInputError) as info:
        EnvConfig(**{key: value}).validate()
    message = str(info.value)
    assert "\n" not in message and f"field 'env.{key}'" in message
    for word in words:
        assert word in message, (word, message)


def test_bad_sensors_fail_at_construction_of_the_gym_env_and_the_train_command_line(tiny_world):
    with pytest.raises(FalconInputError, match="env.sensors"):
        gymnasium.make(ENV_ID, world=tiny_world, sensors=["sonar"])
    register_configs()
    with pytest.raises(FalconInputError) as info:
        check_command_line(["experiment=quickstart", "env.sensors=[depth,sonar]"], CONF_PACKAGE)
    assert "\n" not in str(info.value) and "env.sensors" in str(info.value) and "sonar" in str(info.value)
    check_command_line(["experiment=quickstart", "env.sensors=[lidar]", "env.lidar_beams=180"], CONF_PACKAGE)
