"""A finished run's small result folder (``export.*``, :mod:`falcon.trainer.export_config`): the sweep's unit.

After training, :func:`export_run` writes into ``export.dir``:

- ``curve.jsonl``: each saved policy (and the start, at frame 0) scored on the
  first ``export.curve_episodes`` episodes of ``export.curve_split`` with
  humans: frames, training seconds, Suc / SPL / PSC / H-Coll;
- ``eval/<dataset>_<split>/``: the final policy scored on every episode of each
  ``export.evaluate`` split (``falcon-eval``'s ``summary.json`` and its
  ``episodes.jsonl`` gzipped), seed ``export.seed``;
- ``config.yaml`` (the resolved config), ``summary.json`` (the training
  summary), ``metrics.jsonl.gz``, ``policy_final.pt`` when at most
  ``export.max_policy_mib``, and ``run.json`` (commit, machine, date, frames,
  training seconds);
- ``done.json`` last: the run is finished. :func:`finished` finds it, and
  ``falcon-train`` then skips the run (exit 0), so an interrupted sweep resumes
  where it stopped. An evaluation already in the folder is not redone.
"""

from __future__ import annotations

import dataclasses
import datetime
import gzip
import json
import logging
import os
import platform
import shutil
import subprocess
from pathlib import Path

from omegaconf import OmegaConf

from falcon.atomic import write_bytes, write_text
from falcon.cli.out_folder import write_failed, writable_folder
from falcon.runfiles import EPISODES_FILE, METRICS_FILE, SUMMARY_FILE, TABLE_METRICS, dumps, read_json, write_json
from falcon.trainer.checkpoint import start_checkpoint
from falcon.trainer.config import TrainConfig

log = logging.getLogger(__name__)

DONE_FILE = "done.json"
CURVE_FILE = "curve.jsonl"
RUN_FILE = "run.json"
EVAL_DIR = "eval"
CURVE_METRICS = TABLE_METRICS  # (success, spl, stl, psc, h_coll)


def finished(cfg: TrainConfig) -> Path | None:
    """``export.dir/done.json`` when the run's results are complete, else None."""
    if cfg.export.dir is None:
        return None
    done = Path(cfg.export.dir) / DONE_FILE
    return done if done.is_file() else None


def eval_folder_name(entry: str) -> str:
    """``social-proc-home/test`` -> ``social-proc-home_test`` (a folder under ``eval/``)."""
    dataset, _, split = entry.rpartition("/")
    return f"{Path(dataset).name.removesuffix('.json.gz')}_{split}"


def commit_of(path: Path) -> str | None:
    """The git commit of the checkout holding ``path`` (``+dirty`` when it has changes), None outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=path, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=path,
                               capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def machine() -> str:
    """One line about this machine (CPU, cores, OS)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, Python {platform.python_version()}"


def _means(summary: dict) -> dict:
    return {k: v["mean"] for k, v in summary["metrics"].items() if isinstance(v, dict) and "mean" in v}


def _score(policy: str, dataset: str, split: str, out: Path, cfg: TrainConfig, episodes: int | None) -> dict:
    """``falcon-eval`` of ``policy`` into ``out`` (skipped when ``out`` already holds a summary); its summary."""
    from falcon.cli.eval import parse_overrides, run

    if (out / SUMMARY_FILE).is_file():
        return read_json(out / SUMMARY_FILE)
    e = cfg.export
    argv = [f"policy={policy}", f"dataset={dataset}", f"split={split}", f"seed={e.seed}", f"num_envs={e.num_envs}",
            "progress=false", f"out={out}", f"name={cfg.label or cfg.name}"]
    if episodes is not None:
        argv.append(f"max_episodes={episodes}")
    # the run's data folder, its share of the cores and its depth resolution (a shipped start's file carries none)
    run_env = {k: getattr(cfg.env, k) for k in ("data_dir", "renderer_threads", "resolution")
               if getattr(cfg.env, k) is not None}
    env = run_env | dict(e.env)
    argv += [f"env.{key}={json.dumps(value)}" for key, value in env.items()]
    return run(parse_overrides(argv), argv)


def gzip_episodes(folder: Path) -> None:
    """Replaces a falcon-eval folder's ``episodes.jsonl`` by ``episodes.jsonl.gz`` (what a committed result keeps)."""
    plain = folder / EPISODES_FILE
    if plain.is_file():
        write_bytes(folder / (EPISODES_FILE + ".gz"), gzip.compress(plain.read_bytes(), mtime=0))
        plain.unlink()


def _curve(cfg: TrainConfig, run_dir: Path, out: Path, started_from: str | None) -> list[dict]:
    """Scores the start and every saved policy on the curve episodes; the rows of ``curve.jsonl``."""
    from falcon.reporting.checkpoint_curves import run_checkpoints

    e = cfg.export
    points = [(started_from, 0, 0, 0.0)] if started_from else []
    points += [(str(s.path), s.update, s.frames, s.wall_seconds) for s in run_checkpoints(run_dir)]
    rows = []
    for policy, update, frames, seconds in points:
        folder = out / "curve" / f"update_{update:06d}"
        summary = _score(policy, cfg.env.dataset, e.curve_split, folder, cfg, e.curve_episodes)
        rows.append({"update": update, "frames": frames, "wall_seconds": round(seconds, 1),
                     "episodes": summary["meta"]["num_episodes"],
                     **{k: v for k, v in _means(summary).items() if k in CURVE_METRICS}})
    shutil.rmtree(out / "curve", ignore_errors=True)  # the rows hold what the figure needs
    return rows


def export_run(cfg: TrainConfig, run_dir: str | Path, summary: dict, overrides: list[str] | None = None) -> Path:
    """Scores the finished run and writes ``export.dir`` (see the module doc); returns the folder."""
    e = cfg.export
    run_dir = Path(run_dir)
    out = Path(e.dir)
    with writable_folder(out, field="export.dir"):
        try:
            start = start_checkpoint(cfg)  # the start's score is the curve's frame 0
            curve = _curve(cfg, run_dir, out, str(start) if start is not None else None) if e.curve_episodes else []
            final = Path(summary["policy_checkpoint"])
            for entry in e.evaluate:
                dataset, _, split = entry.rpartition("/")
                folder = out / EVAL_DIR / eval_folder_name(entry)
                _score(str(final), dataset, split, folder, cfg, None)
                gzip_episodes(folder)
            if curve:
                write_text(out / CURVE_FILE, "".join(dumps(r) + "\n" for r in curve))
            hydra_config = run_dir / ".hydra" / "config.yaml"
            config_text = (hydra_config.read_text() if hydra_config.is_file()
                           else OmegaConf.to_yaml(OmegaConf.structured(cfg)))
            write_text(out / "config.yaml", config_text)
            write_json(out / SUMMARY_FILE, summary)
            metrics = run_dir / METRICS_FILE
            if metrics.is_file():
                write_bytes(out / (METRICS_FILE + ".gz"), gzip.compress(metrics.read_bytes(), mtime=0))
            policy_copied = final.is_file() and final.stat().st_size <= e.max_policy_mib * 2**20
            if policy_copied:
                write_bytes(out / final.name, final.read_bytes())
            info = {
                "name": cfg.name, "label": cfg.label, "table_row": cfg.table_row, "seed": cfg.seed,
                "commit": commit_of(Path(__file__).resolve().parent), "machine": machine(),
                "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                "frames": summary.get("frames"), "updates": summary.get("updates"),
                "wall_seconds": summary.get("wall_seconds"), "training_seconds": summary.get("training_seconds"),
                "started_from": summary.get("started_from"),
                "overrides": list(overrides or []), "policy_copied": policy_copied,
                "export": dataclasses.asdict(e),
            }
            write_json(out / RUN_FILE, info)
            files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
            write_text(out / DONE_FILE, json.dumps({"date": info["date"], "files": files}, indent=1) + "\n")
        except OSError as err:  # a full disk, a folder gone read-only
            raise write_failed(err, out, field="export.dir") from None
    log.info("results of %s (seed %d) in %s", cfg.name, cfg.seed, out)
    return out
