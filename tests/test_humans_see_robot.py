"""Humans who see the robot: env.humans_see_robot, env.robot_responsibility, env.distracted_fraction.

The reference trajectories in ``tests/data/humans_see_robot_reference.json`` were
recorded with the code as it stood before these keys (``run`` below, default
config, and the old ``humans_avoid_robot=true``): ``false`` must reproduce the
first bit for bit, ``orca`` at the reciprocal share the second.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from env_fixtures import ROOM_ID, episode, room_config, room_scene, room_world
from falcon.envs.config import EnvConfig
from falcon.errors import FalconInputError
from falcon.sim.episodes.episodes import (
    default_human_attention,
    episode_to_json,
    human_attention,
    load_episodes,
    save_episodes,
)
from falcon.sim.robot import TURN_LEFT
from falcon.sim.simulator import SocialNavSimulator

REFERENCE = Path(__file__).parent / "data" / "humans_see_robot_reference.json"
CONTACT = 0.25 + 0.3  # m, robot radius + human radius
OPEN_ROOM = (12.0, 8.0)  # m, walls far from the encounter: ORCA's program stays feasible
ROBOT = (6.0, 4.1)  # the stopped robot, 0.1 m off the human's line so that ORCA picks a side
HEAD_ON = ((1.0, 4.0), (11.0, 4.0), (11.0, 7.0))  # start, goal 1, goal 2: straight at the robot


def simulate(episodes, actions, size=(8.0, 6.0), seed=0, **cfg):
    """Human positions and velocities after each action, and the simulator."""
    sim = SocialNavSimulator(room_world(episodes, size=size),
                             room_config(end_on_human_collision=False, max_steps=1000, **cfg), seed=seed)
    sim.reset()
    pos, vel, pose = [], [], []
    for a in actions:
        sim.step(np.array([a]))
        pos.append(sim.crowd.positions[0].copy())
        vel.append(sim.crowd.velocities[0].copy())
        pose.append(sim.pose[0].copy())
    return np.array(pos), np.array(vel), np.array(pose), sim


def head_on(steps=40, humans=(HEAD_ON,), attention=None, **cfg):
    """A human walking at a robot that only turns on the spot (TURN_LEFT: it never moves)."""
    ep = episode(start=ROBOT, goal=(6.0, 7.0), humans=humans)
    ep.human_attention = attention
    return simulate([ep], [TURN_LEFT] * steps, size=OPEN_ROOM, **cfg)


def gaps(pos, human=0):
    return np.linalg.norm(pos[:, human] - np.asarray(ROBOT), axis=-1)


# --- today's behaviour ---------------------------------------------------------------
def reference_run(**cfg):
    """The scenario the reference file was recorded from (a robot walking and turning among two humans)."""
    ref = json.loads(REFERENCE.read_text())
    ep = episode(start=(4.0, 3.0), goal=(7.5, 1.0), yaw=3.14159, speeds=[1.0, 0.9],
                 humans=[[(1.0, 3.0), (7.0, 3.1), (7.0, 5.0)], [(6.5, 1.0), (1.0, 1.2), (1.5, 5.0)]])
    pos, vel, pose, _ = simulate([ep], ref["actions"], seed=3, **cfg)
    return ref, pos[:, :2], vel[:, :2], pose


def as_arrays(recorded):
    return [np.array([step[k] for step in recorded]) for k in range(3)]


@pytest.mark.parametrize("cfg", [{}, {"humans_see_robot": "false"}, {"humans_see_robot": False},
                                 {"humans_see_robot": "false", "robot_responsibility": 1.0, "distracted_fraction": 0.5}])
def test_false_reproduces_the_crowd_of_before_bit_for_bit(cfg):
    ref, pos, vel, pose = reference_run(**cfg)
    want_pos, want_vel, want_pose = as_arrays(ref["false"])
    np.testing.assert_array_equal(pos, want_pos)
    np.testing.assert_array_equal(vel, want_vel)
    np.testing.assert_array_equal(pose, want_pose)


@pytest.mark.parametrize("cfg", [{"humans_see_robot": "orca"}, {"humans_avoid_robot": True}])
def test_orca_at_the_reciprocal_share_is_the_old_avoid_robot_switch(cfg):
    ref, pos, vel, _ = reference_run(**cfg)
    want_pos, want_vel, _ = as_arrays(ref["avoid_robot_true"])
    np.testing.assert_array_equal(pos, want_pos)
    np.testing.assert_array_equal(vel, want_vel)
    assert np.abs(pos - as_arrays(ref["false"])[0]).max() > 0.1  # (the humans did react to the robot)


# --- orca ------------------------------------------------------------------------------
def test_a_human_who_sees_a_stopped_robot_passes_it_without_contact():
    pos, _, pose, sim = head_on(humans_see_robot="orca", robot_responsibility=1.0)
    assert np.all(pose[:, :2] == ROBOT)  # the robot stood still
    assert gaps(pos).min() >= CONTACT
    assert pos[-1, 0, 0] > 10.5  # and got past it, to its goal
    assert sim.crowd.cfg.avoid_robot and sim.crowd.cfg.robot_radius == sim.robot_cfg.radius == 0.25
    through, _, _, _ = head_on()
    assert gaps(through).min() < 0.15  # false: it walks through the robot


def test_the_humans_share_scales_their_first_avoiding_step():
    """At the first step the robot's line binds, the change of velocity is ``share x u``: twice as large at 1.0."""
    _, v_false, _, _ = head_on(steps=20)
    _, v_half, _, _ = head_on(steps=20, humans_see_robot="orca")
    _, v_all, _, _ = head_on(steps=20, humans_see_robot="orca", robot_responsibility=1.0)
    k = np.flatnonzero(np.any(v_half[:, 0] != v_false[:, 0], axis=1))[0]
    assert k > 0 and np.flatnonzero(np.any(v_all[:, 0] != v_false[:, 0], axis=1))[0] == k  # same state until then
    dodge_half, dodge_all = v_half[k, 0] - v_false[k, 0], v_all[k, 0] - v_false[k, 0]
    assert np.linalg.norm(dodge_half) > 1e-3
    np.testing.assert_allclose(dodge_all, 2.0 * dodge_half, rtol=1e-9, atol=1e-12)
    pos_half, _, _, _ = head_on(humans_see_robot="orca")
    pos_all, _, _, _ = head_on(humans_see_robot="orca", robot_responsibility=1.0)
    assert np.abs(pos_all[:, 0, 1] - 4.0).max() != np.abs(pos_half[:, 0, 1] - 4.0).max()  # it deviates otherwise


def test_distracted_humans_walk_through_the_robot_like_false():
    through, v_through, _, _ = head_on()
    pos, vel, _, sim = head_on(humans_see_robot="orca", robot_responsibility=1.0, distracted_fraction=1.0)
    assert sim.crowd.distracted[0, 0]
    np.testing.assert_array_equal(pos, through)
    np.testing.assert_array_equal(vel, v_through)


def test_each_human_is_distracted_by_its_own_attention():
    """Recorded attention 0.9 / 0.1 with fraction 0.5: the first sees the robot, the second walks through it."""
    crossing = ((6.1, 7.4), (6.1, 0.7), (1.0, 0.7))  # from the top, through the robot, 2 m ahead of the other
    pos, _, _, sim = head_on(humans=(HEAD_ON, crossing), attention=np.array([0.9, 0.1]), humans_see_robot="orca",
                             robot_responsibility=1.0, distracted_fraction=0.5)
    assert sim.crowd.distracted[0, :2].tolist() == [False, True]
    assert gaps(pos, 0).min() >= CONTACT
    assert gaps(pos, 1).min() < 0.2
    # Without a record, the attention is derived from the episode id: the same humans every time.
    _, _, _, sim = head_on(humans=(HEAD_ON, crossing), humans_see_robot="orca", distracted_fraction=0.5)
    want = default_human_attention(sim.world.episodes[0].episode_id, 2) < 0.5
    assert sim.crowd.distracted[0, :2].tolist() == want.tolist()


# --- attention in episode files --------------------------------------------------------
def test_derived_attention_is_per_episode_and_human():
    a = default_human_attention("17", 5)
    assert np.all((0 <= a) & (a < 1)) and len(set(a.tolist())) == 5
    np.testing.assert_array_equal(default_human_attention("17", 3), a[:3])  # human i's value does not depend on n
    np.testing.assert_array_equal(default_human_attention("17", 5), a)
    assert not np.array_equal(default_human_attention("18", 5), a)


@pytest.fixture(scope="module")
def room_files(tmp_path_factory):
    """The empty room exported as a scene file, with its Scene."""
    from falcon.sim.scenes.loading import load_scene
    from falcon.sim.scenes.procedural import export_scene

    root = tmp_path_factory.mktemp("scenes")
    export_scene(room_scene(), root / Path(ROOM_ID).parent)
    return root, load_scene(root / ROOM_ID)


def two_humans(episode_id="4"):
    return episode(start=(1.0, 1.0), goal=(7.0, 5.0), episode_id=episode_id,
                   humans=[((1.0, 5.0), (7.0, 1.0), (4.0, 3.0)), ((7.0, 5.0), (1.0, 1.0), (4.0, 2.0))])


def test_episode_files_record_attention_only_where_given(room_files, tmp_path):
    root, scene = room_files
    plain, marked = two_humans("1"), two_humans("2")
    marked.human_attention = np.array([0.25, 0.75])
    assert not any("attention" in k for k in episode_to_json(plain, scene)["info"])  # built-in files stay as they were
    path = save_episodes(tmp_path / "eps.json.gz", [plain, marked], {ROOM_ID: scene})
    back = load_episodes(path, root)
    assert back[0].human_attention is None
    np.testing.assert_array_equal(human_attention(back[0]), default_human_attention("1", 2))
    np.testing.assert_array_equal(back[1].human_attention, [0.25, 0.75])
    # A file recording only some humans: the others get the derived value.
    data = json.loads(gzip.decompress(path.read_bytes()))
    del data["episodes"][1]["info"]["human_1_attention"]
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    np.testing.assert_array_equal(load_episodes(path, root)[1].human_attention,
                                  [0.25, default_human_attention("2", 2)[1]])


@pytest.mark.parametrize("value", [1.0, -0.1, "high", None, True, float("nan")])
def test_a_malformed_attention_names_the_file_episode_and_field(room_files, tmp_path, value):
    root, scene = room_files
    rec = episode_to_json(two_humans("e-7"), scene)
    rec["info"]["human_1_attention"] = value
    path = tmp_path / "bad.json.gz"
    path.write_bytes(gzip.compress(json.dumps({"episodes": [rec]}).encode()))
    with pytest.raises(FalconInputError) as err:
        load_episodes(path, root)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and "'e-7'" in msg and "info.human_1_attention" in msg
    assert "[0, 1)" in msg and err.value.field == "info.human_1_attention"


# --- config ------------------------------------------------------------------------------
@pytest.mark.parametrize(("key", "value", "accepted"), [
    ("humans_see_robot", "yes", "false | orca"),
    ("humans_see_robot", True, "false | orca"),
    ("humans_see_robot", "ORCA", "false | orca"),
    ("robot_responsibility", 0.0, "(0, 1]"),
    ("robot_responsibility", 1.5, "(0, 1]"),
    ("robot_responsibility", "all", "(0, 1]"),
    ("robot_responsibility", True, "(0, 1]"),
    ("distracted_fraction", -0.1, "[0, 1]"),
    ("distracted_fraction", 1.01, "[0, 1]"),
    ("distracted_fraction", float("nan"), "[0, 1]"),
    ("humans_avoid_robot", "yes", "true | false"),
])
def test_bad_values_raise_one_line_naming_the_key(key, value, accepted):
    with pytest.raises(FalconInputError) as err:
        EnvConfig(**{key: value}).validate()
    msg = str(err.value)
    assert "\n" not in msg and f"env.{key}" in msg and accepted in msg and repr(value) in msg


def test_yaml_false_and_the_deprecated_key_resolve(caplog):
    from omegaconf import OmegaConf

    schema = OmegaConf.structured(EnvConfig)
    for text, sight in (("humans_see_robot: false", "false"), ("humans_see_robot: orca", "orca"), ("{}", "false"),
                        ("humans_avoid_robot: true", "orca")):
        cfg = OmegaConf.to_object(OmegaConf.merge(schema, OmegaConf.create(text)))
        assert cfg.validate().robot_sight == sight
    assert "humans_avoid_robot is deprecated" in caplog.text


# --- the figure ------------------------------------------------------------------------
def test_crowd_png_draws_the_robot_the_humans_see(tmp_path, capsys):
    from falcon.cli.data import main

    out = tmp_path / "yield.png"
    args = ["crowd-png", "--family", "home", "--seed", "0", "--steps", "16", "--out", str(out)]
    assert main(args + ["--humans-see-robot", "orca", "--robot-responsibility", "1.0"]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert "humans_see_robot=orca, closest human-robot gap" in capsys.readouterr().out
    assert main(args + ["--humans-see-robot", "orca", "--robot-responsibility", "1.5"]) == 2
    assert "--robot-responsibility" in capsys.readouterr().err
    assert main(args + ["--humans-see-robot", "orca", "--robot-speed", "-1"]) == 2

