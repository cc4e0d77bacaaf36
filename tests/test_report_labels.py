"""falcon-report rows: each Table II row's label and place live in its experiment YAML and travel with the run."""

from __future__ import annotations

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from falcon.cli.report import main
from falcon.cli.train import CONF_DIR
from falcon.reporting.labels import RowLabel, row_label, row_order, shipped_labels
from falcon.trainer.config import register_configs
from falcon.trainer.loggers import RunLogger

#: SPEC Table II, top to bottom (the oracle the YAMLs must reproduce)
TABLE_II = ["PointNav", "+Count", "+Pos", "+Traj", "+SCP", "Count+Pos+Traj", "Falcon (all)", "Proximity-Aware",
            "Falcon, SCP x50 (not the paper's)"]  # (the last: the row beyond the paper, conf/experiment/ablation/falcon_scp50.yaml)


def _run(root, name, seed, success, saved: dict | None = None):
    """A finished run dir: metrics, summary and (like falcon-train) the saved Hydra config."""
    run_dir = root / name / f"seed{seed}"
    logger = RunLogger(run_dir, "csv", exp_name=name)
    logger.log({"episode/spl": success / 2, "episode/success": success}, update=1, frames=100)
    logger.write_summary({"name": name, "seed": seed, "validation": {"policy": {"success": success, "spl": success / 2}}})
    logger.close()
    if saved is not None:
        (run_dir / ".hydra").mkdir()
        OmegaConf.save(OmegaConf.create(saved), run_dir / ".hydra" / "config.yaml")


def test_the_ablation_experiments_declare_table_ii_in_order():
    rows = {name: row for name, row in shipped_labels().items() if name.startswith("ablation_")}
    assert len(rows) == len(list((CONF_DIR / "experiment" / "ablation").glob("*.yaml")))
    assert [rows[n].label for n in row_order(rows)] == TABLE_II
    assert sorted(r.table_row for r in rows.values()) == list(range(1, len(TABLE_II) + 1))


def test_the_table_reads_each_row_from_the_runs_saved_config(tmp_path, capsys):
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        composed = OmegaConf.to_container(compose("config", overrides=["experiment=ablation/pointnav"]))
    _run(tmp_path, "ablation_pointnav", 0, 0.2, saved=composed)  # a falcon-train run: its own saved config
    _run(tmp_path, "ablation_falcon", 0, 0.4, saved={"name": "ablation_falcon", "label": "Falcon, retuned", "table_row": 9})
    _run(tmp_path, "my_variant", 0, 0.6, saved={"name": "my_variant", "label": "Mine", "table_row": 0})
    _run(tmp_path, "ablation_scp", 0, 0.3)  # no saved config (an older run): the shipped experiment's row
    _run(tmp_path, "zz_unnamed", 0, 0.1)  # neither: its name, after the numbered rows
    assert main(["ablation", str(tmp_path)]) == 0
    labels = [line.split("|")[1].strip() for line in capsys.readouterr().out.strip().splitlines()[2:]]
    assert labels == ["Mine", "PointNav", "+SCP", "Falcon, retuned", "zz_unnamed"]


def test_a_summary_label_wins_and_unknown_names_keep_their_name():
    assert row_label("ablation_falcon", {"label": "From summary", "table_row": 3}, {"label": "From config"}) == \
        RowLabel("From summary", 3)
    assert row_label("ablation_falcon", None, {}) == RowLabel("Falcon (all)", 7)
    assert row_label("never_shipped") == RowLabel("never_shipped", None)
