"""falcon-report ablation: Table II layout (mean ± std over seeds) and the SPL curve from run dirs."""

from __future__ import annotations

from PIL import Image

from falcon.cli.report import main
from falcon.trainer.loggers import RunLogger


def _run(root, name, seed, success, spl_curve, validation=True):
    run_dir = root / name / f"seed{seed}"
    logger = RunLogger(run_dir, "csv", exp_name=name)
    for i, spl in enumerate(spl_curve, start=1):
        logger.log({"episode/spl": spl, "episode/success": success}, update=i, frames=100 * i)
    summary = {"name": name, "seed": seed}
    if validation:
        summary["validation"] = {"policy": {"success": success, "spl": success / 2, "stl": 0.3, "psc": 0.9, "h_coll": 0.1},
                                 "random": {"success": 0.0}}
    logger.write_summary(summary)
    logger.close()


def test_ablation_table_and_curve(tmp_path, capsys):
    for seed, success in enumerate((0.4, 0.5, 0.6)):
        _run(tmp_path, "ablation_falcon", seed, success, [0.1, 0.2, 0.3, 0.4])
        _run(tmp_path, "ablation_pointnav", seed, success / 2, [0.0, 0.1, 0.1, 0.2])
    _run(tmp_path, "my_variant", 0, 0.7, [0.5, 0.5], validation=False)
    assert main(["ablation", str(tmp_path), "--window", "2"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[0].startswith("| method | seeds | Suc | SPL | STL | PSC | H-Coll |")
    assert out[2].startswith("| PointNav | 3 | 25.00 ± 5.00 | 12.50 ± 2.50 | 30.00 ± 0.00 |")
    assert out[3].startswith("| Falcon (all) | 3 | 50.00 ± 10.00 | 25.00 ± 5.00 |")
    assert out[4].startswith("| my_variant (training) | 1 | 70.00 ± 0.00 | 50.00 ± 0.00 | - |")
    assert (tmp_path / "ablation_table.md").read_text().strip().splitlines() == out
    with Image.open(tmp_path / "ablation_spl_curve.png") as image:
        assert image.format == "PNG" and image.size[0] > 300


def test_ablation_errors_are_one_line(tmp_path, capsys):
    assert main(["ablation", str(tmp_path / "nope")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["ablation", str(tmp_path)]) == 2
    assert "holds no training runs" in capsys.readouterr().err
