"""SPEC §4 reward transforms against hand-computed numbers, and the stack on a batched env."""

from __future__ import annotations

import doctest
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

import falcon.envs.transforms.collision as collision_mod
import falcon.envs.transforms.pointnav as pointnav_mod
import falcon.envs.transforms.proximity as proximity_mod
import falcon.envs.transforms.stack as stack_mod
import falcon.envs.transforms.trajectory as trajectory_mod
from falcon import keys
from falcon.envs.transforms.collision import CollisionPenalty
from falcon.envs.transforms.pointnav import PointNavReward
from falcon.envs.transforms.proximity import ProximityPenalty
from falcon.envs.transforms.stack import RewardConfig, build_reward_transforms
from falcon.envs.transforms.trajectory import TrajectoryObstructionPenalty
from falcon.errors import FalconInputError
from fake_privileged_env import FakePrivilegedEnv


def _td(batch, entries):
    return TensorDict(entries, batch_size=batch)


def _close(actual, expected, tol=1e-7):
    assert torch.allclose(actual, torch.as_tensor(expected, dtype=actual.dtype), atol=tol), (actual, expected)


@pytest.mark.parametrize("module", [pointnav_mod, collision_mod, proximity_mod, trajectory_mod, stack_mod])
def test_docstring_examples_run(module):
    result = doctest.testmod(module, raise_on_error=False)
    assert result.attempted > 0 and result.failed == 0


def test_pointnav_reward_formula_on_a_2x2_batch():
    t = PointNavReward(beta_distance=1.5, slack=0.002, beta_success=10.0)
    td = TensorDict(
        {
            keys.GEODESIC_DELTA: torch.tensor([[[-0.2], [0.1]], [[0.0], [-0.25]]]),
            keys.SUCCESS: torch.tensor([[[False], [False]], [[True], [True]]]),
            keys.REWARD: torch.tensor([[[0.5], [0.0]], [[0.0], [0.0]]]),
        },
        batch_size=[2, 2],
    )
    t(td)
    # -1.5*Δd - 0.002 + 10*succ: 0.3-0.002, -0.15-0.002, 10-0.002, 0.375-0.002+10
    _close(td[keys.R_POINTNAV], [[[0.298], [-0.152]], [[9.998], [10.373]]], 1e-6)
    _close(td[keys.REWARD], [[[0.798], [-0.152]], [[9.998], [10.373]]], 1e-6)


def test_pointnav_weights_switch_parts_off_without_nan():
    t = PointNavReward(beta_distance=0.0, slack=0.0, beta_success=2.0)
    td = _td([2], {keys.GEODESIC_DELTA: torch.tensor([[math.inf], [0.3]]), keys.SUCCESS: torch.tensor([[True], [False]])})
    t(td)  # no "reward" entry yet: the term starts it
    _close(td[keys.R_POINTNAV], [[2.0], [0.0]])
    _close(td[keys.REWARD], [[2.0], [0.0]])


def test_collision_penalty_static_plus_human_is_subtracted():
    t = CollisionPenalty(beta_static_collision=0.005, beta_human_collision=0.015)
    td = _td(
        [4],
        {
            keys.STATIC_COLLISION: torch.tensor([[False], [True], [False], [True]]),
            keys.HUMAN_COLLISION: torch.tensor([[False], [False], [True], [True]]),
            keys.REWARD: torch.ones(4, 1),
        },
    )
    t(td)
    _close(td[keys.R_COLLISION], [[0.0], [0.005], [0.015], [0.02]])
    _close(td[keys.REWARD], [[1.0], [0.995], [0.985], [0.98]], 1e-6)


def test_collision_weight_zero_still_writes_zeros():
    t = CollisionPenalty(0.0, 0.0)
    td = _td([2], {keys.STATIC_COLLISION: torch.ones(2, 1, dtype=torch.bool), keys.HUMAN_COLLISION: torch.ones(2, 1, dtype=torch.bool)})
    t(td)
    _close(td[keys.R_COLLISION], torch.zeros(2, 1))


def _proximity_td(geo):
    # human 0: 0.5 m, 1: 1.0 m, 2: 2.5 m (outside the radius), 3: 0.3 m but absent
    dist = torch.tensor([[0.5, 1.0, 2.5, 0.3]]).expand(len(geo), 4)
    mask = torch.tensor([[True, True, True, False]]).expand(len(geo), 4)
    return _td([len(geo)], {keys.HUMAN_DIST: dist, keys.HUMAN_MASK: mask, keys.GEODESIC_TO_GOAL: torch.tensor(geo).unsqueeze(-1), keys.REWARD: torch.zeros(len(geo), 1)})


def test_proximity_penalty_counts_present_humans_within_radius():
    t = ProximityPenalty(beta_proximity=0.003, proximity_radius=2.0, proximity_sigma=2.0, goal_cancel_distance=2.0)
    td = t(_proximity_td([5.0, 2.0, 1.99]))
    expected = 0.003 * (math.exp(-0.25) + math.exp(-0.5))  # = 0.004155996
    _close(td[keys.R_PROXIMITY], [[expected], [expected], [0.0]])  # goal at 1.99 m: cancelled; at 2.0 m: not
    _close(td[keys.REWARD], [[-expected], [-expected], [0.0]])


def test_proximity_radius_sigma_and_cancel_distance_are_parameters():
    t = ProximityPenalty(beta_proximity=1.0, proximity_radius=3.0, proximity_sigma=1.0, goal_cancel_distance=0.5)
    td = t(_proximity_td([1.0]))
    _close(td[keys.R_PROXIMITY], [[math.exp(-0.5) + math.exp(-1.0) + math.exp(-2.5)]], 1e-6)
    edge = _td([1], {keys.HUMAN_DIST: torch.tensor([[3.0]]), keys.HUMAN_MASK: torch.tensor([[True]]), keys.GEODESIC_TO_GOAL: torch.tensor([[9.0]])})
    _close(t(edge)[keys.R_PROXIMITY], [[0.0]])  # d == radius is outside ("d < 2.0 m")


def _trajectory_td(geo, h=5):
    future = torch.ones(1, 3, h, 2)  # far from the robot (|p| = 1.41 m)
    future[0, 0, 0] = torch.tensor([0.03, 0.0])  # human 0 at k=1: 1/2
    future[0, 0, 3] = torch.tensor([0.0, -0.04])  # human 0 at k=4: 1/5
    future[0, 1, 1] = torch.tensor([0.02, 0.02])  # human 1 at k=2: 1/3
    future[0, 1, 4] = torch.tensor([0.05, 0.0])  # exactly at the threshold: not within
    future[0, 2, :] = 0.0  # human 2 on the robot at every k, but absent
    mask = torch.tensor([[True, True, False]])
    return _td([1], {keys.HUMAN_FUTURE: future, keys.HUMAN_MASK: mask, keys.GEODESIC_TO_GOAL: torch.tensor([[geo]]), keys.REWARD: torch.zeros(1, 1)})


def test_trajectory_obstruction_weights_near_futures_more():
    t = TrajectoryObstructionPenalty(beta_trajectory=0.0005, trajectory_threshold=0.05, goal_cancel_distance=2.0)
    td = t(_trajectory_td(3.0))
    expected = 0.0005 * (1 / 2 + 1 / 5 + 1 / 3)  # = 0.000516667
    _close(td[keys.R_TRAJECTORY], [[expected]], 1e-9)
    _close(td[keys.REWARD], [[-expected]], 1e-9)
    _close(t(_trajectory_td(1.5))[keys.R_TRAJECTORY], [[0.0]])  # goal within 2 m: cancelled


def test_trajectory_threshold_is_a_parameter():
    t = TrajectoryObstructionPenalty(beta_trajectory=1.0, trajectory_threshold=0.051, goal_cancel_distance=0.0)
    _close(t(_trajectory_td(3.0))[keys.R_TRAJECTORY], [[1 / 2 + 1 / 5 + 1 / 3 + 1 / 6]], 1e-6)


def test_terms_accept_unbatched_and_3d_batches():
    for batch in ([], [2, 3, 2]):
        env_like = FakePrivilegedEnv(num_envs=2).reset()[keys.PRIVILEGED]
        one = env_like[0]
        td = TensorDict({keys.PRIVILEGED: one.expand(*batch).clone() if batch else one}, batch_size=batch)
        for t in build_reward_transforms(episode_sums=False):
            t(td)
        for term, _ in stack_mod.TERM_KEYS:
            assert td[term].shape == (*batch, 1)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: PointNavReward(beta_distance=-1.0), "reward.beta_distance"),
        (lambda: CollisionPenalty(beta_human_collision=float("nan")), "reward.beta_human_collision"),
        (lambda: ProximityPenalty(proximity_sigma=0.0), "reward.proximity_sigma"),
        (lambda: TrajectoryObstructionPenalty(trajectory_threshold="far"), "reward.trajectory_threshold"),
        (lambda: build_reward_transforms({"beta_prox": 1.0}), "reward.beta_prox"),
    ],
)
def test_bad_weights_fail_at_construction(make, field):
    with pytest.raises(FalconInputError, match=field.replace(".", r"\.")):
        make()


def test_set_keys_remaps_inputs_and_output():
    t = ProximityPenalty(beta_proximity=1.0, proximity_sigma=1.0).set_keys(human_dist="d", term=("logs", "prox"))
    td = _td([1], {"d": torch.tensor([[1.0]]), keys.HUMAN_MASK: torch.tensor([[True]]), keys.GEODESIC_TO_GOAL: torch.tensor([[5.0]])})
    t(td)
    _close(td["logs", "prox"], [[math.exp(-1.0)]], 1e-6)
    assert keys.R_PROXIMITY not in td.keys(True, True)
    assert ("d") in t.in_keys and ("logs", "prox") in t.out_keys
    with pytest.raises(FalconInputError, match="accepted"):
        t.set_keys(distance="x")
    t.set_keys(human_dist=None)
    assert t.tensor_keys.human_dist == keys.HUMAN_DIST


def test_reset_writes_zero_terms_and_partial_reset_keeps_others():
    env = TransformedEnv(FakePrivilegedEnv(num_envs=3), build_reward_transforms())
    td = env.reset()
    for term, total in stack_mod.TERM_KEYS:
        assert torch.equal(td[term], torch.zeros(3, 1))
        assert torch.equal(td[total], torch.zeros(3, 1))
    td = env.step(env.rand_action(td))
    from torchrl.envs.utils import step_mdp

    nxt = step_mdp(td)
    before = nxt[keys.EPISODE_REWARD].clone()
    nxt["_reset"] = torch.tensor([[True], [False], [False]])
    after = env.reset(nxt)
    assert after[keys.EPISODE_REWARD][0].item() == 0.0
    assert torch.equal(after[keys.EPISODE_REWARD][1:], before[1:])


def test_stack_passes_check_env_specs_and_sums_the_terms():
    env = TransformedEnv(FakePrivilegedEnv(num_envs=3, max_steps=5), build_reward_transforms())
    check_env_specs(env)
    assert env.reward_keys == [keys.REWARD]
    torch.manual_seed(0)
    data = env.rollout(20, break_when_any_done=False)
    nxt = data["next"]
    total = nxt[keys.R_POINTNAV] - nxt[keys.R_COLLISION] - nxt[keys.R_PROXIMITY] - nxt[keys.R_TRAJECTORY]
    _close(nxt[keys.REWARD], total, 1e-6)
    # the collision penalty reads this step's flags (in "next"), not the previous step's (at the root)
    flags = 0.005 * nxt[keys.STATIC_COLLISION].float() + 0.015 * nxt[keys.HUMAN_COLLISION].float()
    _close(nxt[keys.R_COLLISION], flags)
    assert nxt[keys.R_COLLISION].abs().sum() > 0 and nxt[keys.R_PROXIMITY].abs().sum() > 0
    assert nxt["done"].sum() >= 3  # several episode ends, so the resets below are exercised
    # episode totals: running sums that restart after each done
    for term, total_key in [(keys.REWARD, keys.EPISODE_REWARD)] + list(stack_mod.TERM_KEYS):
        running = torch.zeros(3, 1)
        for t in range(data.shape[1]):
            running = running + nxt[term][:, t]
            _close(nxt[total_key][:, t], running, 1e-5)
            running = torch.where(nxt["done"][:, t], 0.0, running)


def test_config_mapping_and_zero_weights():
    stack = build_reward_transforms({"beta_proximity": 0.0, "beta_trajectory": 0.0, "slack": 0.01}, episode_sums=False)
    assert len(stack) == 4 and stack[0].slack == 0.01
    env = TransformedEnv(FakePrivilegedEnv(num_envs=2), stack)
    data = env.rollout(5, break_when_any_done=False)
    assert torch.equal(data["next", keys.R_PROXIMITY], torch.zeros(2, 5, 1))
    assert torch.equal(data["next", keys.R_TRAJECTORY], torch.zeros(2, 5, 1))
    assert RewardConfig.from_mapping({"beta_success": 5.0}).beta_success == 5.0
