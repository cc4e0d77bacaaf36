"""Every shipped config composes, validates and builds what it names; every key is commented."""

from __future__ import annotations

import dataclasses
import importlib.util
import re
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from falcon.cli.train import CONF_DIR
from falcon.envs.config import EnvConfig
from falcon.envs.transforms.stack import RewardConfig, build_reward_transforms
from falcon.errors import FalconInputError
from falcon.modules.actor_critic import build_policy
from falcon.trainer import config as schema
from falcon.trainer.build import build_aux
from falcon.trainer.callbacks import make_viz_callback
from falcon.trainer.config import register_configs, to_train_config, validate_config
from fake_socialnav_env import FakeSocialNavEnv

EXPERIMENTS = sorted(str(p.relative_to(CONF_DIR / "experiment").with_suffix("")) for p in (CONF_DIR / "experiment").rglob("*.yaml"))
GROUP_SCHEMAS = {"env": EnvConfig, "reward": RewardConfig, "model": schema.ModelConfig, "aux": schema.AuxConfig,
                 "trainer": schema.TrainerConfig, "logger": schema.LoggerConfig, "viz": schema.VizConfig,
                 "collector": schema.CollectorConfig}
ABLATIONS = {"pointnav", "count", "pos", "traj", "scp", "spm", "falcon", "proximity",
             "falcon_scp50"}  # Table II, Proximity-Aware, and the scaled-SCP row beyond the paper


@pytest.fixture(scope="module", autouse=True)
def hydra_conf():
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        yield


def _compose(*overrides):
    return compose("config", overrides=list(overrides), return_hydra_config=True)


def _options(group):
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def test_every_table_ii_row_and_the_two_stages_ship():
    assert {e.split("/")[1] for e in EXPERIMENTS if e.startswith("ablation/")} == ABLATIONS
    assert {"pointnav_pretrain", "quickstart"} <= set(EXPERIMENTS)


def test_an_experiment_must_be_chosen():
    with pytest.raises(Exception, match="experiment"):
        compose("config")


def _instantiate(cfg: schema.TrainConfig) -> None:
    """Builds every part the config names, at its sizes, without building datasets."""
    env = FakeSocialNavEnv(num_envs=2, resolution=cfg.env.resolution, max_humans=cfg.env.max_humans,
                           horizon=cfg.env.future_horizon)
    net = build_policy(env.observation_spec, env.action_spec, cfg.model.variant, **cfg.model.overrides)
    assert net.variant.name == cfg.model.variant
    heads, aux = build_aux(cfg, env, net.variant.hidden_size)
    assert sorted(heads) == sorted(cfg.aux.heads) == sorted(aux)
    stack = build_reward_transforms(cfg.reward)
    assert len(stack) >= 4
    assert make_viz_callback(cfg.viz.name, cfg.viz.options, Path(".")) is None or cfg.viz.name != "none"


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_each_experiment_composes_validates_and_instantiates(experiment):
    composed = _compose(f"experiment={experiment}")
    cfg = validate_config(to_train_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"])))
    assert cfg.name == experiment.replace("/", "_")
    if experiment == "quickstart":  # a fresh timestamped folder per run, so the README command can be rerun
        assert composed.hydra.run.dir.startswith("outputs/quickstart/")
    else:  # one folder per (experiment, seed), so resume=true finds it again
        assert composed.hydra.run.dir == f"outputs/{cfg.name}/seed0"
    _instantiate(cfg)
    if experiment.startswith("ablation/"):
        assert cfg.env.humans
    if experiment == "ablation/falcon":
        assert sorted(cfg.aux.heads) == ["count", "position", "trajectory"] and cfg.reward.beta_trajectory > 0
    if experiment == "pointnav_pretrain":
        assert not cfg.env.humans and cfg.reward.beta_proximity == 0 and not cfg.aux.heads
    if experiment.startswith("ablation/"):  # a Table II row: falcon-report reads its label and place from here
        assert cfg.label and cfg.table_row is not None


@pytest.mark.parametrize("group", sorted(GROUP_SCHEMAS))
def test_each_group_option_composes(group):
    for option in _options(group):
        composed = _compose("experiment=ablation/falcon", f"{group}={option}")
        cfg = to_train_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]))
        package = schema.LOGGER_BACKENDS.get(cfg.logger.backend)
        if package and importlib.util.find_spec(package) is None:
            with pytest.raises(FalconInputError, match=package):
                validate_config(cfg)
            continue
        validate_config(cfg)
        _instantiate(cfg)


@pytest.mark.parametrize("group", sorted(GROUP_SCHEMAS))
def test_group_files_set_only_schema_fields(group):
    """A group option holds only what it changes (tests/test_config_defaults.py); every key it sets is a field."""
    fields = {f.name for f in dataclasses.fields(GROUP_SCHEMAS[group])}
    for path in (CONF_DIR / group).glob("*.yaml"):
        unknown = sorted(set(OmegaConf.load(path).keys()) - fields)
        assert not unknown, f"{path.name}: keys that are not {GROUP_SCHEMAS[group].__name__} fields: {unknown}"


def test_every_yaml_key_is_commented():
    key_line = re.compile(r"^\s*[A-Za-z_][\w.]*:")
    for path in CONF_DIR.rglob("*.yaml"):
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if key_line.match(line) and "#" not in line and not line.rstrip().endswith(":"):
                pytest.fail(f"{path.relative_to(CONF_DIR)}:{number} has no comment: {line.strip()}")


def test_bad_override_names_the_key():
    composed = _compose("experiment=quickstart", "model.variant=resnet9000")
    cfg = to_train_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]))
    with pytest.raises(FalconInputError, match="model.variant.*accepted"):
        validate_config(cfg)
