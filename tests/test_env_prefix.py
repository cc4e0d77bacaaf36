"""``env.max_episodes``: an env of a split's first N episodes plays them exactly as the whole split's env does."""

from __future__ import annotations

import pytest
from env_fixtures import tiny_config, tiny_data_dir  # noqa: F401 (fixture)

from falcon.baselines.astar import AStarPolicy
from falcon.envs.config import EnvConfig
from falcon.envs.make_env import make_env, make_world
from falcon.errors import FalconInputError
from falcon.evaluation.runner import evaluate


def test_a_prefix_holds_only_its_scenes_and_plays_its_episodes_as_the_whole_split(tiny_data_dir):  # noqa: F811
    whole = make_world(tiny_config(tiny_data_dir, episode_order="sequential"))
    prefix = make_world(tiny_config(tiny_data_dir, episode_order="sequential", max_episodes=3))
    assert [e.episode_id for e in prefix.episodes] == [e.episode_id for e in whole.episodes[:3]]
    assert len(prefix.scenes) == 1 < len(whole.scenes)  # (4 episodes a scene: the second scene is not needed)
    records = []
    for n in (None, 3):
        env = make_env(tiny_config(tiny_data_dir, episode_order="sequential", num_envs=2, max_episodes=n), seed=0)
        records.append(evaluate(env, AStarPolicy.from_env(env), 3, progress=False).records)
    assert records[0] == records[1]


@pytest.mark.parametrize("value", [0, -1, 2.5, True])
def test_an_impossible_prefix_is_one_line(value):
    with pytest.raises(FalconInputError, match="max_episodes.*an integer >= 1, or null"):
        EnvConfig(max_episodes=value).validate()
