"""``falcon-train``: the Hydra app that trains one policy (or sweeps many with ``-m``).

Examples::

    falcon-train experiment=quickstart
    falcon-train experiment=pointnav_pretrain
    falcon-train experiment=pointnav_imitation                   # PointNav by DAgger from the A* oracle
    falcon-train experiment=ablation/falcon init_from=outputs/pointnav_pretrain/seed0/checkpoints/policy_final.pt
    falcon-train experiment=ablation/falcon resume=true          # continue an interrupted run
    falcon-train -m experiment=ablation/pointnav,ablation/falcon seed=0,1,2

Configs live in ``conf/`` (``config.yaml`` + groups env, reward, model, aux,
trainer, logger, viz, experiment); each run writes ``metrics.jsonl``,
``summary.json``, ``logs/`` and ``checkpoints/`` in its Hydra run dir. A bad
config value ends the run before any work with one line naming the key and
the accepted values (exit code 2), and so does a run folder that cannot be
written (a full disk, missing permissions). Ctrl-C (or SIGTERM) lets the
current update finish, writes a full checkpoint of it and prints the command
that resumes the run (exit code 130, SIGTERM 143); a second Ctrl-C stops at once.
"""

from __future__ import annotations

import logging
import sys
from importlib.resources import files
from typing import TYPE_CHECKING
from pathlib import Path

from omegaconf import DictConfig

from falcon.errors import FalconInputError
from falcon.runfiles import TABLE_COLUMNS
from falcon.trainer.collection import CollectorFailure

if TYPE_CHECKING:
    from falcon.trainer.config import TrainConfig

log = logging.getLogger("falcon.cli.train")

# conf/ at the repository root, installed as this package (pyproject.toml package-dir), so a wheel carries it.
CONF_PACKAGE = "falcon.conf"
CONF_DIR = Path(str(files(CONF_PACKAGE)))


#: the end-of-run table's row names for the validation entries that are not the trained policy's
ROW_LABELS = {"start": "start (init_from)", "astar": "A*", "orca": "ORCA"}


def format_summary(summary: dict) -> str:
    """The end-of-run table: validation metrics (percent) of the policy and its comparisons (random, start, A*)."""
    lines = [f"{summary['name']} (seed {summary['seed']}): {summary['updates']} updates, {summary['frames']} frames, "
             f"{summary['fps']:.0f} frames/s, started from {summary['started_from']}"]
    rows = summary.get("validation") or {}
    source = f"{summary.get('validation_split', 'val')} split"
    if not rows and summary.get("train_last10pct"):
        rows, source = {"policy": summary["train_last10pct"]}, "training episodes, last 10% of updates"
    if not rows:
        return "\n".join(lines)
    lines.append(f"metrics (%) on {source}:")
    lines.append("| policy | episodes | " + " | ".join(label for _, label in TABLE_COLUMNS) + " |")
    lines.append("|---|---|" + "---|" * len(TABLE_COLUMNS))
    for name, metrics in rows.items():
        cells = [f"{100 * metrics[k]:.1f}" if k in metrics else "-" for k, _ in TABLE_COLUMNS]
        episodes = int(metrics.get("episodes", 0)) or "-"
        lines.append(f"| {ROW_LABELS.get(name, name)} | {episodes} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run(cfg: DictConfig | TrainConfig, run_dir: str | Path) -> dict:
    """Trains from a composed config into ``run_dir``; returns the summary."""
    from falcon.trainer import imitation, ppo_loop
    from falcon.trainer.config import to_train_config

    train_cfg = to_train_config(cfg)
    # algorithm=dagger trains by imitation; any other value goes to PPO, whose config check names the accepted ones
    trainer = imitation if train_cfg.algorithm == "dagger" else ppo_loop
    return trainer.train(train_cfg, run_dir)


def resume_command(task_overrides, run_dir: Path) -> str:
    """The command line that continues this run: its own overrides, its run dir (which may hold ``${now:...}``), resume=true."""
    import shlex

    args = [o for o in task_overrides if o.lstrip("+").split("=", 1)[0] != "resume"]
    return " ".join(["falcon-train", *map(shlex.quote, [*args, f"hydra.run.dir={run_dir}"]), "resume=true"])


def _task(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    from falcon.cli.train_export import export_run, finished
    from falcon.trainer.config import to_train_config
    from falcon.trainer.interrupts import TrainingInterrupted
    from falcon.trainer.run_dir import RunWriteError

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    exporting = False
    try:
        train_cfg = to_train_config(cfg)
        done = finished(train_cfg)
        if done is not None:  # a sweep that resumes: this run's results are complete
            print(f"falcon-train: {train_cfg.name} (seed {train_cfg.seed}) is finished ({done}): skipped", flush=True)
            return
        summary = run(train_cfg, run_dir)
        if train_cfg.export.dir is not None:
            print(format_summary(summary), flush=True)  # first: the export's evaluations take a while
            exporting = True
            export_run(train_cfg, run_dir, summary, list(hc.overrides.task))
            print(f"results: {train_cfg.export.dir}", flush=True)
            return
    except (FalconInputError, RunWriteError) as err:
        print(f"falcon-train: error: {err}", file=sys.stderr)
        sys.exit(2)
    except CollectorFailure as err:  # workers kept dying: a full checkpoint was written, resume=true continues
        print(f"falcon-train: error: {err}", file=sys.stderr)
        sys.exit(3)
    except TrainingInterrupted as stop:  # Ctrl-C / SIGTERM: the update in progress finished and was saved
        how = "" if stop.checkpoint is not None else " (stopped at once: resuming continues from the newest full checkpoint)"
        command = resume_command(hc.overrides.task, run_dir)
        print(f"falcon-train: interrupted at update {stop.update}{how}; resume with: {command}", file=sys.stderr)
        sys.exit(stop.exit_code)
    except KeyboardInterrupt:  # before training started (nothing to save), or while exporting the finished run
        if exporting:
            command = resume_command(hc.overrides.task, run_dir)
            print(f"falcon-train: interrupted while exporting the finished run; finish it with: {command}",
                  file=sys.stderr)
        else:
            print("falcon-train: interrupted before training started", file=sys.stderr)
        sys.exit(130)
    print(format_summary(summary), flush=True)


def experiment_names(conf_dir: Path = CONF_DIR) -> list[str]:
    """The shipped experiments, as ``experiment=`` takes them (``quickstart``, ``ablation/falcon``, ...)."""
    root = conf_dir / "experiment"
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


def usage() -> str:
    """``falcon-train --help`` before an experiment is chosen: the examples, the experiments and the config groups."""
    groups = {d.name: sorted(p.stem for p in d.glob("*.yaml")) for d in sorted(CONF_DIR.iterdir())
              if d.is_dir() and d.name != "experiment" and any(d.glob("*.yaml"))}  # not __pycache__
    lines = [__doc__.strip(), "", "experiments (experiment=NAME):"]
    lines += [f"  {name}" for name in experiment_names()]
    lines += ["", "config groups (GROUP=OPTION):"]
    lines += [f"  {group}: {' | '.join(options)}" for group, options in groups.items()]
    lines += ["", "falcon-train experiment=NAME --help   shows that run's whole config (every key is commented in its schema, falcon/trainer/config.py)."]
    return "\n".join(lines)


def main() -> None:
    """Console entry point (``falcon-train = falcon.cli.train:main``)."""
    import hydra

    from falcon.cli.hydra_errors import check_command_line
    from falcon.trainer.config import register_configs

    args = sys.argv[1:]
    if any(a in ("-h", "--help") for a in args) and not any(a.startswith("experiment=") for a in args):
        print(usage())
        return
    register_configs()
    try:  # before hydra.main: a bad override is one line (exit 2) and leaves no run folder
        check_command_line(args, CONF_PACKAGE)
    except FalconInputError as err:
        print(f"falcon-train: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    hydra.main(config_path=f"pkg://{CONF_PACKAGE}", config_name="config", version_base="1.3")(_task)()


if __name__ == "__main__":
    main()
