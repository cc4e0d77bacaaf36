"""The evaluator: every episode once, deterministic, metrics and tracks that agree, files written atomically."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from eval_world import env_config, make_episodes, make_test_env, make_world

from falcon.baselines.astar import AStarPolicy
from falcon.baselines.orca_policy import OrcaPolicy
from falcon.errors import FalconInputError
from falcon.evaluation.encounters import find_encounters
from falcon.evaluation.files import write_results
from falcon.evaluation.policies import load_policy
from falcon.evaluation.runner import evaluate
from falcon.evaluation.summary import format_summary, summarize
from falcon.modules.actor_critic import build_policy
from falcon.runfiles import EPISODE_METRICS, read_episodes, read_eval_summary, read_trajectories
from falcon.checkpoints import save_policy_checkpoint


@pytest.fixture(scope="module")
def world():
    return make_world(make_episodes(10, seed=3, humans=True))


def test_every_episode_once_in_order_and_the_same_numbers_for_the_same_seed(world):
    runs = []
    for _ in range(2):
        env = make_test_env(world, env_config(num_envs=4, resolution=8), seed=5)  # 4 does not divide 10
        runs.append(evaluate(env, OrcaPolicy.from_env(env), progress=False).records)
    first = runs[0]
    assert [r["episode_index"] for r in first] == list(range(10))
    assert [r["episode_id"] for r in first] == [e.episode_id for e in world.episodes]
    assert first == runs[1]
    for r in first:
        assert set(EPISODE_METRICS) <= set(r) and {"human_count", "episode_id", "scene_id", "end"} <= set(r)
        assert r["human_count"] == world.episodes[r["episode_index"]].human_num
        assert (r["end"] == "success") == bool(r["success"])
        assert (r["end"] == "human_collision") <= bool(r["h_coll"])


def test_max_episodes_takes_the_first_ones_and_bad_settings_fail(world):
    env = make_test_env(world, env_config(num_envs=3, resolution=8), seed=0)
    records = evaluate(env, AStarPolicy.from_env(env), num_episodes=4, progress=False).records
    assert [r["episode_index"] for r in records] == [0, 1, 2, 3]
    with pytest.raises(FalconInputError, match="max_episodes"):
        evaluate(env, AStarPolicy.from_env(env), num_episodes=11, progress=False)
    cfg = env_config(num_envs=2, resolution=8)
    cfg.episode_order = "random"
    env = make_test_env(world, cfg, seed=0)
    with pytest.raises(FalconInputError, match="episode_order"):
        evaluate(env, AStarPolicy.from_env(env), progress=False)


def test_recorded_tracks_match_the_metrics(world):
    env = make_test_env(world, env_config(num_envs=4, resolution=8), seed=0)
    result = evaluate(env, AStarPolicy.from_env(env), num_episodes=6, record=True, progress=False)
    assert sorted(result.tracks) == list(range(6))
    for r in result.records:
        track = result.tracks[r["episode_index"]]
        assert track["robot"].shape == (r["num_steps"] + 1, 3)
        walked = np.linalg.norm(np.diff(track["robot"][:, :2], axis=0), axis=1).sum()
        assert walked == pytest.approx(r["path_length"], abs=1e-3)
        ep = world.episodes[r["episode_index"]]
        assert np.allclose(track["robot"][0, :2], ep.start, atol=1e-5)
        assert np.allclose(track["goal"], ep.goal, atol=1e-5)
        assert track["human_mask"][0].sum() == ep.human_num
        assert track["map"].dtype == bool and track["map"].any()


def test_result_files_round_trip_and_leave_no_temporary_files(tmp_path, world):
    env = make_test_env(world, env_config(num_envs=4, resolution=8), seed=0)
    result = evaluate(env, AStarPolicy.from_env(env), num_episodes=4, record=True, progress=False)
    meta = {"method": "A*", "dataset": "test-world", "split": "test", "seed": 0}
    summary = summarize(result.records, meta)
    write_results(tmp_path, result.records, summary, result.tracks)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episodes.jsonl", "summary.json", "trajectories.npz"]
    assert read_episodes(tmp_path / "episodes.jsonl") == result.records
    back = read_eval_summary(tmp_path)
    assert back["metrics"]["success"]["n"] == 4
    assert back["metrics"]["spl"]["mean"] == pytest.approx(np.mean([r["spl"] for r in result.records]))
    tracks = read_trajectories(tmp_path / "trajectories.npz")
    assert np.array_equal(tracks[2]["robot"], result.tracks[2]["robot"])
    assert "A* on test-world/test" in format_summary(back)


def test_a_learned_policy_checkpoint_evaluates_reproducibly_in_both_conventions_and_another_shape_is_refused(
        tmp_path, world):
    short = dict(num_envs=2, resolution=16, max_steps=20)  # an untrained policy wanders: cap the episodes
    env = make_test_env(world, env_config(**short), seed=0)
    torch.manual_seed(0)
    net = build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16)
    path = save_policy_checkpoint(tmp_path / "policy_final.pt", net, {"name": "tiny-test", "seed": 0})
    runs = {}
    for actions in ("sampled", "argmax", "sampled", "argmax"):
        env = make_test_env(world, env_config(**short), seed=0)
        loaded = load_policy(str(path), env)
        assert loaded.method == "tiny-test" and loaded.kind == "checkpoint"
        for t in loaded.env_transforms:
            env.append_transform(t)
        torch.manual_seed(1)  # (the sampled actions' draws)
        runs.setdefault(actions, []).append(
            [r["num_steps"] for r in evaluate(env, loaded.module, num_episodes=3, progress=False, actions=actions).records])
    for actions, (first, second) in runs.items():
        assert first == second and len(first) == 3, actions  # same seed, same episodes
    assert runs["sampled"][0] != runs["argmax"][0]  # the conventions act differently
    with pytest.raises(FalconInputError, match="sampled | argmax"):
        evaluate(env, loaded.module, num_episodes=1, progress=False, actions="greedy")
    # The same file on an env with another image size: the weights cannot fit.
    other = make_test_env(world, env_config(**{**short, "resolution": 24}), seed=0)
    with pytest.raises(FalconInputError, match="another model shape"):
        load_policy(str(path), other)
    with pytest.raises(FalconInputError, match="policy"):
        load_policy(str(tmp_path / "missing.pt"), other)


def test_encounter_kinds_by_relative_heading():
    t = np.arange(24) * 0.25
    robot = np.stack([t, np.zeros(24), np.zeros(24)], -1)  # +x at 1 m/s
    mask = np.ones((24, 3), bool)
    humans = np.stack([
        np.stack([1.0 + 0.9 * t, np.full(24, 0.1)], -1),  # ahead, same way, slower: following
        np.stack([np.full(24, 3.0), -3.0 + t], -1),  # crossing at right angles: intersection
        np.stack([7.0 - t, np.full(24, -0.7)], -1),  # toward the robot: frontal approach
    ], axis=1)
    kinds = {e.human: e.kind for e in find_encounters(robot, humans, mask, dt=0.25)}
    assert kinds == {0: "following", 1: "intersection", 2: "frontal"}
    # A human standing still makes no encounter.
    still = np.repeat(np.array([[[2.0, 0.5]]]), 24, axis=0)
    assert find_encounters(robot, still, np.ones((24, 1), bool)) == []


def test_summary_breaks_success_down_by_human_count(world):
    recs = [{m: 1.0 for m in EPISODE_METRICS} | {"human_count": 1},
            {m: 0.0 for m in EPISODE_METRICS} | {"human_count": 3},
            {m: 1.0 for m in EPISODE_METRICS} | {"human_count": 3}]
    s = summarize(recs, {"method": "x"})
    assert s["by_human_count"]["3"]["success"] == {"mean": 0.5, "std": 0.5, "n": 2}
    with pytest.raises(FalconInputError):
        summarize([], {"method": "x"})
