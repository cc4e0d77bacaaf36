"""``falcon-train``: the Hydra app that trains one policy (or sweeps many with ``-m``).

Examples::

    falcon-train experiment=quickstart
    falcon-train experiment=pointnav_pretrain
    falcon-train experiment=ablation/falcon init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
    falcon-train experiment=ablation/falcon resume=true          # continue an interrupted run
    falcon-train -m experiment=ablation/pointnav,ablation/falcon seed=0,1,2

Configs live in ``conf/`` (``config.yaml`` + groups env, reward, model, aux,
trainer, logger, viz, experiment); each run writes ``metrics.jsonl``,
``summary.json``, ``logs/`` and ``checkpoints/`` in its Hydra run dir. A bad
config value ends the run before any work with one line naming the key and
the accepted values (exit code 2).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from omegaconf import DictConfig

from falcon.errors import FalconInputError
from falcon.trainer.collectors import CollectorFailure

log = logging.getLogger("falcon.cli.train")

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
_COLUMNS = (("success", "Suc"), ("spl", "SPL"), ("stl", "STL"), ("psc", "PSC"), ("h_coll", "H-Coll"))


def format_summary(summary: dict) -> str:
    """The end-of-run table: validation metrics (percent) of the policy and the random baseline."""
    lines = [f"{summary['name']} (seed {summary['seed']}): {summary['updates']} updates, {summary['frames']} frames, "
             f"{summary['fps']:.0f} frames/s, started from {summary['started_from']}"]
    rows = summary.get("validation") or {}
    source = f"{summary.get('validation_split', 'val')} split"
    if not rows and summary.get("train_last10pct"):
        rows, source = {"policy": summary["train_last10pct"]}, "training episodes, last 10% of updates"
    if not rows:
        return "\n".join(lines)
    lines.append(f"metrics (%) on {source}:")
    lines.append("| policy | episodes | " + " | ".join(label for _, label in _COLUMNS) + " |")
    lines.append("|---|---|" + "---|" * len(_COLUMNS))
    for name, metrics in rows.items():
        cells = [f"{100 * metrics[k]:.1f}" if k in metrics else "-" for k, _ in _COLUMNS]
        episodes = int(metrics.get("episodes", 0)) or "-"
        lines.append(f"| {name} | {episodes} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run(cfg: DictConfig, run_dir: str | Path) -> dict:
    """Trains from a composed config into ``run_dir``; returns the summary."""
    from falcon.trainer.config import to_train_config
    from falcon.trainer.ppo_loop import train

    return train(to_train_config(cfg), run_dir)


def _task(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        summary = run(cfg, run_dir)
    except FalconInputError as err:
        print(f"falcon-train: error: {err}", file=sys.stderr)
        sys.exit(2)
    except CollectorFailure as err:  # workers kept dying: a full checkpoint was written, resume=true continues
        print(f"falcon-train: error: {err}", file=sys.stderr)
        sys.exit(3)
    print(format_summary(summary), flush=True)


def experiment_names(conf_dir: Path = CONF_DIR) -> list[str]:
    """The shipped experiments, as ``experiment=`` takes them (``quickstart``, ``ablation/falcon``, ...)."""
    root = conf_dir / "experiment"
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


def usage() -> str:
    """``falcon-train --help`` before an experiment is chosen: the examples, the experiments and the config groups."""
    groups = {d.name: sorted(p.stem for p in d.glob("*.yaml")) for d in sorted(CONF_DIR.iterdir())
              if d.is_dir() and d.name != "experiment"}
    lines = [__doc__.strip(), "", "experiments (experiment=NAME):"]
    lines += [f"  {name}" for name in experiment_names()]
    lines += ["", "config groups (GROUP=OPTION):"]
    lines += [f"  {group}: {' | '.join(options)}" for group, options in groups.items()]
    lines += ["", "falcon-train experiment=NAME --help   shows that run's whole config, every key commented in conf/."]
    return "\n".join(lines)


def main() -> None:
    """Console entry point (``falcon-train = falcon.cli.train:main``)."""
    import hydra

    from falcon.trainer.config import register_configs

    args = sys.argv[1:]
    if any(a in ("-h", "--help") for a in args) and not any(a.startswith("experiment=") for a in args):
        print(usage())
        return
    register_configs()
    hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")(_task)()


if __name__ == "__main__":
    main()
