"""``pretrained:NAME``: the shipped-start registry, how init_from and falcon-eval resolve it, and its bad input."""

from __future__ import annotations

import json
import logging

import pytest
import torch
from env_fixtures import episode, room_config, room_world, tiny_config
from policy_specs import single_thread  # noqa: F401 (autouse fixture)

from falcon import keys, pretrained
from falcon.checkpoints import save_policy_checkpoint
from falcon.envs.make_env import make_env
from falcon.errors import FalconInputError
from falcon.evaluation.policies import check_policy_spec, checkpoint_env_hints, load_policy
from falcon.evaluation.runner import evaluate
from falcon.modules.actor_critic import build_policy
from falcon.trainer.checkpoint import scratch_reason, start_checkpoint
from falcon.trainer.config import TrainConfig, validate_config
from falcon.trainer.ppo_loop import PPOTrainer

ROOM = room_world([episode((1.0, 1.0), (3.0, 1.0), episode_id=str(k)) for k in range(4)])


def room_factory(env_cfg, reward_cfg, seed):
    return make_env(env_cfg, reward_cfg, seed, world=ROOM)


def _card(name: str, **fields) -> dict:
    base = {"name": name, "model": "tiny", "resolution": 16, "command": "falcon-train ...", "commit": "abc",
            "frames": 1, "wall_seconds": 1.0, "machine": "test", "date": "2026-12-17", "val": {}}
    return {**base, **fields}


@pytest.fixture
def shelf(tmp_path, monkeypatch):
    """A starts folder with one real tiny policy at 16x16 (hidden 16) and its card, standing in for the package's."""
    env = room_factory(room_config(num_envs=1), None, 0)
    net = build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16)
    save_policy_checkpoint(tmp_path / "tiny-16.pt", net, {"name": "PointNav start"})
    (tmp_path / "tiny-16.json").write_text(json.dumps(_card("tiny-16", overrides={"hidden_size": 16})))
    (tmp_path / "orphan.json").write_text(json.dumps(_card("orphan")))  # a card without its checkpoint is not listed
    monkeypatch.setattr(pretrained, "FOLDER", tmp_path)
    return tmp_path


def _cfg(init_from: str | None, *, humans: bool = False, resolution: int = 16, hidden: int = 16) -> TrainConfig:
    cfg = TrainConfig(name="start", init_from=init_from)
    cfg.env.num_envs, cfg.env.resolution, cfg.env.max_steps, cfg.env.humans = 2, resolution, 10, humans
    cfg.env.renderer_threads = 1
    cfg.model.variant, cfg.model.overrides = "tiny", {"hidden_size": hidden}
    cfg.trainer.rollout_length, cfg.trainer.total_frames, cfg.trainer.num_threads = 4, 8, 1
    cfg.trainer.num_minibatches = 1
    cfg.logger.progress_bar = False
    return cfg


def test_the_registry_lists_matches_and_resolves_starts(shelf):
    assert pretrained.names() == ["tiny-16"]
    assert pretrained.matching("tiny", 16, {"hidden_size": 16}) == "tiny-16"
    assert pretrained.matching("tiny", 16) is None and pretrained.matching("tiny", 64, {"hidden_size": 16}) is None
    assert pretrained.resolve("pretrained:auto", "tiny", 16, {"hidden_size": 16}) == ("tiny-16", shelf / "tiny-16.pt")
    assert pretrained.resolve("pretrained:auto", "falcon_mini", 128) == (None, None)
    assert pretrained.checkpoint_path("pretrained:tiny-16") == shelf / "tiny-16.pt"


def test_auto_passes_over_a_start_that_a_newer_matching_card_supersedes(shelf):
    (shelf / "tiny-16-v2.pt").write_bytes((shelf / "tiny-16.pt").read_bytes())
    (shelf / "tiny-16-v2.json").write_text(json.dumps(_card("tiny-16-v2", overrides={"hidden_size": 16})))
    assert pretrained.matching("tiny", 16, {"hidden_size": 16}) == "tiny-16"  # two alike: the first by name
    (shelf / "tiny-16-v2.json").write_text(json.dumps(_card("tiny-16-v2", overrides={"hidden_size": 16},
                                                            supersedes=["tiny-16"])))
    assert pretrained.matching("tiny", 16, {"hidden_size": 16}) == "tiny-16-v2"
    assert pretrained.resolve("pretrained:tiny-16", "tiny", 16, {"hidden_size": 16})[0] == "tiny-16"  # still named
    (shelf / "tiny-16-v2.json").write_text(json.dumps(_card("tiny-16-v2", supersedes="tiny-16")))
    with pytest.raises(FalconInputError, match=r"tiny-16-v2\.json.*supersedes.*accepted: a list of start names"):
        pretrained.card("tiny-16-v2")
    # a card of another shape supersedes nothing for this one
    (shelf / "tiny-16-v2.json").write_text(json.dumps(_card("tiny-16-v2", supersedes=["tiny-16"])))
    assert pretrained.matching("tiny", 16, {"hidden_size": 16}) == "tiny-16"


def test_a_start_of_another_shape_is_one_line_naming_both_shapes(shelf):
    with pytest.raises(FalconInputError) as err:
        pretrained.resolve("pretrained:tiny-16", "falcon_mini", 128)
    message = str(err.value)
    assert "\n" not in message and "init_from" in message
    assert "model tiny with overrides {'hidden_size': 16} at 16x16" in message and "model falcon_mini at 128x128" in message
    with pytest.raises(FalconInputError, match="no shipped start 'nope'; accepted: pretrained:tiny-16 or pretrained:auto"):
        pretrained.resolve("pretrained:nope", "tiny", 16)


def test_a_malformed_card_names_its_file_and_the_missing_field(shelf):
    (shelf / "tiny-16.json").write_text(json.dumps({"name": "tiny-16", "model": "tiny"}))
    with pytest.raises(FalconInputError, match=r"tiny-16\.json: field 'resolution': card lacks"):
        pretrained.card("tiny-16")
    (shelf / "tiny-16.json").write_text("{not json")
    with pytest.raises(FalconInputError, match="unreadable card"):
        pretrained.card("tiny-16")


def test_the_training_config_checks_a_start_before_building_anything(shelf):
    validate_config(_cfg("pretrained:tiny-16"))
    validate_config(_cfg("pretrained:auto", resolution=64))  # auto without a match: allowed, starts from scratch
    with pytest.raises(FalconInputError, match="this run is model tiny with overrides {'hidden_size': 16} at 64x64"):
        validate_config(_cfg("pretrained:tiny-16", resolution=64))
    with pytest.raises(FalconInputError, match="init_from.*no shipped start 'tiny-64'"):
        validate_config(_cfg("pretrained:tiny-64"))
    with pytest.raises(FalconInputError, match="pretrained:NAME \\(a shipped start: tiny-16\\)"):
        validate_config(_cfg("no/such/policy.pt"))


def test_auto_loads_the_matching_start_and_a_socialnav_run_from_scratch_warns(shelf, tmp_path, caplog):
    assert start_checkpoint(_cfg("pretrained:auto")) == shelf / "tiny-16.pt"
    trainer = PPOTrainer(_cfg("pretrained:auto"), tmp_path / "auto", env_factory=room_factory)
    start = torch.load(shelf / "tiny-16.pt", weights_only=True)["network"]
    actor = [k for k in start if k.startswith("actor_head.")]
    assert actor and all(torch.equal(trainer.net.state_dict()[k], start[k]) for k in actor)
    assert trainer.started_from.startswith("init_from:pretrained:auto") and "tiny-16.pt" in trainer.started_from
    trainer._close_collector()
    caplog.set_level(logging.INFO, logger="falcon")
    cfg = _cfg("pretrained:auto", humans=True, hidden=24)  # no start of hidden 24
    assert start_checkpoint(cfg) is None and "no shipped start is model tiny" in scratch_reason(cfg)
    PPOTrainer(cfg, tmp_path / "scratch", env_factory=room_factory)._close_collector()
    warned = [r for r in caplog.records if r.levelno == logging.WARNING and "from scratch" in r.getMessage()]
    assert len(warned) == 1 and "no shipped start is model tiny with overrides {'hidden_size': 24}" in warned[0].getMessage()
    caplog.clear()
    # PointNav from scratch: INFO only
    PPOTrainer(_cfg(None, humans=False), tmp_path / "pointnav", env_factory=room_factory)._close_collector()
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING and "from scratch" in r.getMessage()]


def test_falcon_eval_reads_a_start_by_name(shelf):
    check_policy_spec("pretrained:tiny-16")
    hints = checkpoint_env_hints("pretrained:tiny-16")
    assert hints["resolution"] == 16 and set(hints) <= {"resolution", "sensors", "action"}
    assert hints.get("sensors", ["depth"]) == ["depth"] and hints.get("action", "discrete") == "discrete"
    env = room_factory(room_config(num_envs=1), None, 0)
    loaded = load_policy("pretrained:tiny-16", env)
    assert loaded.method == "PointNav start" and loaded.meta["start"] == "pretrained:tiny-16"
    assert loaded.meta["checkpoint"] == str((shelf / "tiny-16.pt").resolve())
    with pytest.raises(FalconInputError, match="field 'policy'.*accepted: pretrained:tiny-16$"):
        check_policy_spec("pretrained:orphan")


# --- the starts shipped in the package ---------------------------------------------------------------------------
SHIPPED = pretrained.names()


def test_the_package_ships_the_start_the_ablations_default_to():
    assert pretrained.matching("tiny", 64) in SHIPPED  # experiment=ablation/* model=tiny env.resolution=64, quickstart


@pytest.mark.parametrize("name", SHIPPED)
def test_each_shipped_start_loads_with_weights_only_matches_its_card_and_beats_random(name, tmp_path):
    card = pretrained.card(name)
    path = pretrained.checkpoint_path(f"{pretrained.PREFIX}{name}")
    assert path.stat().st_size <= 20 * 2**20
    payload = torch.load(path, map_location="cpu", weights_only=True)
    assert payload["variant"]["name"] == card["model"] and card["val"]["episodes"] >= 200
    for key in ("frames", "wall_seconds", "commit", "command", "machine", "date"):
        assert card[key], key
    # easy episodes: goals 1.5-4 m away in two procedural val scenes, no humans
    easy = {"num_scenes": 2, "episodes_per_scene": 6, "sampler": {"min_geodesic": 1.5, "max_geodesic": 4.0}}
    cfg = tiny_config(tmp_path, num_envs=4, resolution=card["resolution"], humans=False, max_steps=150,
                      episode_order="sequential", extra=easy)
    scores = {}
    for policy in ("start", "random"):
        env = make_env(cfg, seed=0)
        if policy == "start":
            loaded = load_policy(f"{pretrained.PREFIX}{name}", env)  # (the weights must fit the env's specs)
            for t in loaded.env_transforms:
                env.append_transform(t)
            module = loaded.module
        else:
            def module(td, spec=env.action_spec):
                return td.set(keys.ACTION, spec.rand())
        torch.manual_seed(0)
        scores[policy] = sum(r["success"] for r in evaluate(env, module, 12, progress=False).records) / 12
    assert scores["start"] >= 5 / 12 and scores["start"] > scores["random"] + 0.3, scores  # (start 7/12, random 0/12)
