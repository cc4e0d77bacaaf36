"""Each run's row in falcon-report tables: its label and place, from the experiment config that trained it.

An experiment YAML declares ``label`` and ``table_row`` (``conf/experiment/ablation/*.yaml``: the rows
of SPEC Table II); the run dir's saved Hydra config (``.hydra/config.yaml``) carries them. A run whose
files lack them (trained before they existed, or from Python) takes those of the shipped experiment of
the same ``name``; otherwise its label is its name and its row comes after the numbered ones, by name.

>>> row_label("ablation_falcon")
RowLabel(label='Falcon (all)', table_row=7)
>>> row_label("my_variant", {"label": "Mine"})
RowLabel(label='Mine', table_row=None)
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

log = logging.getLogger(__name__)

SAVED_CONFIG = Path(".hydra") / "config.yaml"  # where Hydra saves a run's composed config in its run dir


@dataclass(frozen=True)
class RowLabel:
    """A run's row: the label printed and its place (None: after the numbered rows)."""

    label: str
    table_row: int | None = None


def saved_config(run_dir: str | Path) -> Mapping | None:
    """The composed config Hydra saved in ``run_dir`` (None when there is none)."""
    path = Path(run_dir) / SAVED_CONFIG
    if not path.is_file():
        return None
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(path))


@functools.cache
def shipped_labels() -> dict[str, RowLabel]:
    """``{experiment name: row}`` of every shipped experiment that declares a label."""
    from omegaconf import OmegaConf

    import falcon.conf  # the shipped configs (conf/ installed as a package)

    root = Path(str(files(falcon.conf))) / "experiment"
    out = {}
    for path in sorted(root.rglob("*.yaml")):
        conf = OmegaConf.load(path)
        if conf.get("name") and conf.get("label"):
            out[str(conf.name)] = RowLabel(str(conf.label), conf.get("table_row"))
    return out


def row_label(name: str, *sources: Mapping | None) -> RowLabel:
    """The row of experiment ``name``: from the first of ``sources`` (summary, saved config) with a label."""
    for source in sources:
        if source and source.get("label"):
            return RowLabel(str(source["label"]), source.get("table_row"))
    return shipped_labels().get(name, RowLabel(name))


def row_order(rows: Mapping[str, RowLabel]) -> list[str]:
    """The names of ``rows`` in table order: numbered rows first, by number, then the others by name."""
    return sorted(rows, key=lambda n: (rows[n].table_row is None, rows[n].table_row or 0, n))
