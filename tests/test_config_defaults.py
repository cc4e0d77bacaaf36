"""Each config value is declared once, and moving values changes no composed config.

The rule (falcon/trainer/config.py): the dataclass schema holds every default
(the schemas are also built from Python without Hydra: tests, the gym wrapper,
benchmarks); a group option YAML holds only what it changes from the schema,
an experiment YAML only what it changes from the groups it picks.

``tests/data/resolved_configs.json`` is the snapshot of every shipped
experiment (and every group option) as composed before the values moved;
regenerate it only for an intended value change::

    python tests/test_config_defaults.py --write
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, ListConfig, OmegaConf

from falcon.cli.train import CONF_DIR
from falcon.trainer.config import TrainConfig, register_configs

SNAPSHOT = Path(__file__).parent / "data" / "resolved_configs.json"
BASE_EXPERIMENT = "ablation/falcon"  # the experiment each group option is composed on
ADDED = ("label", "table_row")  # TrainConfig fields added after the snapshot (falcon-report's row of the run)
ABSENT = object()  # a key the base does not have


def _experiments() -> list[str]:
    root = CONF_DIR / "experiment"
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


def _group_options() -> list[tuple[str, str]]:
    return sorted((p.parent.name, p.stem) for p in CONF_DIR.glob("*/*.yaml") if p.parent.name != "experiment")


def _resolved(*overrides: str) -> dict:
    return OmegaConf.to_container(compose("config", overrides=list(overrides)), resolve=True)


def resolved_configs() -> dict:
    """``{"experiment=NAME": whole config, "GROUP=OPTION": that group's node}``, composed from conf/."""
    register_configs()
    out = {}
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        for name in _experiments():
            out[f"experiment={name}"] = _resolved(f"experiment={name}")
        for group, option in _group_options():
            resolved = _resolved(f"experiment={BASE_EXPERIMENT}", f"{group}={option}")
            out[f"{group}={option}"] = resolved.get(group, resolved)  # (a _global_ option: the whole config)
    return out


def _canonical(value) -> str:
    """JSON text of ``value``, keys sorted (so 64 and 64.0 differ, key order does not)."""
    return json.dumps(value, sort_keys=True)


def _base_groups() -> dict[str, str]:
    """config.yaml's choice per group, e.g. ``{"env": "socialnav", ...}``."""
    entries = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "config.yaml").defaults)
    return {group: option for entry in entries if isinstance(entry, dict) for group, option in entry.items()}


def _repeats(node, base, path: str = "") -> list[tuple[str, object]]:
    """``(dotted key, value)`` of every leaf of ``node`` equal to the same key of ``base``."""
    node, base = _plain(node), _plain(base)
    out = []
    for key, value in node.items():
        where, other = f"{path}{key}", base.get(key, ABSENT) if isinstance(base, dict) else ABSENT
        if isinstance(value, dict) and value and isinstance(other, dict):
            out += _repeats(value, other, where + ".")
        elif other is not ABSENT and _same(value, other):
            out.append((where, value))
    return out


def _same(value, other) -> bool:
    """Equal values; 64 repeats 64.0 (a typed field converts it), True does not repeat 1."""
    if isinstance(value, (int, float)) and isinstance(other, (int, float)):
        return value == other and isinstance(value, bool) == isinstance(other, bool)
    return _canonical(value) == _canonical(other)


def _plain(value):
    """Plain dicts and lists, interpolations left as written."""
    return OmegaConf.to_container(value, resolve=False) if isinstance(value, (DictConfig, ListConfig)) else value


def _schema() -> DictConfig:
    return OmegaConf.structured(TrainConfig)


def _added(snapshot, now, default, path: str = "") -> list[str]:
    """Keys of ``now`` that ``snapshot`` lacks and whose value is not ``default``'s (schema fields added later)."""
    out = []
    for key, value in now.items():
        where, other = f"{path}{key}", default.get(key, ABSENT) if isinstance(default, dict) else ABSENT
        if key not in snapshot:
            if other is ABSENT or _canonical(value) != _canonical(other):
                out.append(where)
        elif isinstance(value, dict) and isinstance(snapshot[key], dict):
            out += _added(snapshot[key], value, other, where + ".")
    return out


def _dropped(snapshot, now):
    """``now`` restricted to the keys ``snapshot`` has (a key ``now`` lost still shows as a change)."""
    if not (isinstance(snapshot, dict) and isinstance(now, dict)):
        return now
    return {k: _dropped(snapshot[k], now[k]) for k in now if k in snapshot}


def test_every_shipped_config_composes_to_the_snapshot():
    """Moving the defaults changed no value: every experiment and group option composes as before.

    Schema fields added since the snapshot may appear, at their schema default;
    the experiments' ``label`` / ``table_row`` (falcon-report's rows) are new
    keys, not moved values.
    """
    snapshot, now = json.loads(SNAPSHOT.read_text()), resolved_configs()
    assert sorted(now) == sorted(snapshot), "experiments or group options added or removed: regenerate the snapshot"
    schema = _plain(_schema())
    for name in now:
        group = name.split("=")[0]
        default = schema[group] if group in schema and group != "experiment" else schema  # (a _global_ option: all)
        added = [k for k in _added(snapshot[name], now[name], default) if k not in ADDED]
        assert not added, f"{name}: keys the snapshot lacks, set to other than their schema default: {added}"
    from falcon.viz.rerun_callback import OPTIONS

    # viz=rerun's options moved out of the YAML: the stream's own defaults are the values the YAML had
    assert now["viz=rerun"]["options"] == {} and snapshot["viz=rerun"]["options"].items() <= OPTIONS.items()  # (+ new options)
    now["viz=rerun"]["options"] = snapshot["viz=rerun"]["options"]
    changed = [name for name in snapshot if _canonical(_dropped(snapshot[name], now[name])) != _canonical(snapshot[name])]
    assert not changed, f"composed values changed for {changed}"


@pytest.mark.parametrize("group", sorted({g for g, _ in _group_options()}))
def test_no_group_option_repeats_a_schema_default(group):
    if group in _schema():
        schema = _schema()[group]
    else:  # a _global_ group (repro): it sets keys of other groups, so its base is the composed config
        register_configs()
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            schema = OmegaConf.create(_resolved(f"experiment={BASE_EXPERIMENT}"))

    def own(option):  # the option's keys, without its defaults list and Hydra's settings
        node = OmegaConf.load(CONF_DIR / group / f"{option}.yaml")
        return OmegaConf.create({k: v for k, v in node.items() if k not in ("defaults", "hydra")})

    repeats = {f"{group}/{option}.yaml": _repeats(own(option), schema) for g, option in _group_options() if g == group}
    assert not any(repeats.values()), f"keys equal to their schema default (delete them): {repeats}"


def test_config_yaml_repeats_no_schema_default():
    top = OmegaConf.load(CONF_DIR / "config.yaml")
    own = OmegaConf.create({k: v for k, v in top.items() if k not in ("defaults", "hydra")})
    assert not _repeats(own, _schema())


@pytest.mark.parametrize("experiment", _experiments())
def test_no_experiment_repeats_the_base_it_extends(experiment):
    """An experiment picks only group options that differ from config.yaml's and sets only keys that differ."""
    conf = OmegaConf.load(CONF_DIR / "experiment" / f"{experiment}.yaml")
    groups = _base_groups()
    picked = {}
    for entry in conf.get("defaults", []):
        ((key, option),) = entry.items()
        group = key.removeprefix("override /")
        assert groups.get(group) != option, f"{experiment}: '{key}: {option}' is config.yaml's choice already"
        picked[group] = option
    chosen = {**groups, **picked}
    top = OmegaConf.load(CONF_DIR / "config.yaml")
    base = OmegaConf.merge(
        _schema(),
        {g: OmegaConf.load(CONF_DIR / g / f"{o}.yaml") for g, o in chosen.items() if g != "experiment" and o is not None},
        {k: v for k, v in top.items() if k not in ("defaults", "hydra")},
    )
    own = OmegaConf.create({k: v for k, v in conf.items() if k not in ("defaults", "hydra")})
    repeats = _repeats(own, base) + _repeats(conf.get("hydra", OmegaConf.create()), top.hydra, "hydra.")
    assert not repeats, f"{experiment}: keys equal to the base's value (delete them): {repeats}"


def test_each_schema_field_is_commented_where_it_is_declared():
    import dataclasses
    import inspect

    from falcon.auxiliary.config import AuxConfig
    from falcon.envs.config import EnvConfig
    from falcon.envs.transforms.reward_config import RewardConfig
    from falcon.sim.config import SimConfig
    from falcon.trainer import config as schema

    classes = [SimConfig, EnvConfig, RewardConfig, AuxConfig] + [
        c for c in vars(schema).values() if dataclasses.is_dataclass(c) and c.__module__ == schema.__name__]
    for cls in classes:
        lines = inspect.getsource(cls).splitlines()
        for name in cls.__dict__.get("__annotations__", {}):
            (line,) = [ln for ln in lines if ln.strip().startswith(f"{name}:")]
            assert "  # " in line, f"{cls.__name__}.{name} has no comment: {line.strip()}"


if __name__ == "__main__":
    from falcon.atomic import write_text

    if sys.argv[1:] != ["--write"]:
        sys.exit(f"usage: python {Path(__file__).name} --write   (rewrites {SNAPSHOT.name}: only for an intended change)")
    write_text(SNAPSHOT, json.dumps(resolved_configs(), sort_keys=True, indent=1) + "\n")
