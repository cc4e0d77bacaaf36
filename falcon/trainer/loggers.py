"""Run logging: a torchrl logger (CSV / TensorBoard / offline W&B) plus ``metrics.jsonl``.

``metrics.jsonl`` in the run dir is the canonical record (one JSON object per
logged update: ``update``, ``frames`` and every scalar, a non-finite one as
``null``; the format lives in :mod:`falcon.runfiles`), read by
``falcon-report``. On resume, rows after the checkpoint's update are dropped
(the file is rewritten atomically) so a resumed run's record has no
duplicates; the CSV backend's per-scalar files get the same treatment.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path

from falcon.atomic import write_text as atomic_write_text
from falcon.errors import FalconInputError
from falcon.runfiles import METRICS_FILE, SUMMARY_FILE, metrics_line, truncate_metrics, write_json

log = logging.getLogger(__name__)


def _truncate_csv_scalars(folder: Path, last_step: int) -> None:
    """Drops rows with step > ``last_step`` from torchrl CSVLogger scalar files."""
    for path in folder.rglob("*.csv"):
        kept = []
        for line in path.read_text().splitlines():
            step = line.split(",", 1)[0]
            try:
                if int(float(step)) <= last_step:
                    kept.append(line + "\n")
            except ValueError:
                break
        atomic_write_text(path, "".join(kept))


def _make_torchrl_logger(backend: str, run_dir: Path, exp_name: str, project: str):
    from torchrl.record.loggers import CSVLogger

    if backend == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    if backend == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    if backend == "wandb":
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(exp_name=exp_name, save_dir=str(run_dir / "logs"), offline=True, project=project)
    raise FalconInputError(f"unknown backend {backend!r}; accepted: csv | tensorboard | wandb", field="logger.backend")


class RunLogger:
    """Writes scalars to ``metrics.jsonl`` and the chosen torchrl logger.

    Args:
        run_dir: the run's folder.
        backend: ``csv`` | ``tensorboard`` | ``wandb``.
        exp_name: experiment name (a sub-folder of ``run_dir/logs``).
        hparams: the resolved config, logged once.
        resume_update: when resuming, the checkpoint's update and frame count
            ``(update, frames)``; later rows are dropped first.
        project: W&B project.
    """

    def __init__(self, run_dir: str | os.PathLike, backend: str = "csv", exp_name: str = "run",
                 hparams: dict | None = None, resume_update: tuple[int, int] | None = None, project: str = "falcon"):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.metrics_path = self.run_dir / METRICS_FILE
        if resume_update is not None:
            update, frames = resume_update
            if self.metrics_path.exists():
                truncate_metrics(self.metrics_path, update)
            if backend == "csv" and (self.run_dir / "logs").is_dir():
                _truncate_csv_scalars(self.run_dir / "logs", frames)
        elif self.metrics_path.exists():
            self.metrics_path.unlink()
        self.backend = backend
        self.logger = _make_torchrl_logger(backend, self.run_dir, exp_name, project)
        if hparams and resume_update is None:
            flat = _flatten(hparams)
            self.logger.log_hparams({k: str(v) for k, v in flat.items()})
        self._file = open(self.metrics_path, "a")

    def log(self, scalars: dict[str, float], *, update: int, frames: int) -> None:
        """One row: ``scalars`` at ``update`` (x axis of the torchrl logger: ``frames``)."""
        row = {"update": int(update), "frames": int(frames)}
        for name, value in scalars.items():
            value = float(value)
            row[name] = value if math.isfinite(value) else None
            if math.isfinite(value):
                self.logger.log_scalar(name, value, step=int(frames))
        self._file.write(metrics_line(row))
        self._file.flush()
        if self.backend == "csv":
            # torchrl's CSVExperiment keeps every logged value in memory as well as on disk;
            # over a 15 M-frame run that is steady RAM growth for nothing (the files hold them)
            self.logger.experiment.scalars.clear()

    def write_summary(self, summary: dict) -> Path:
        """``summary.json`` (final metrics, validation), atomically, in strict JSON (NaN as null)."""
        return write_json(self.run_dir / SUMMARY_FILE, summary)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()
        experiment = getattr(self.logger, "experiment", None)
        for f in getattr(experiment, "files", {}).values():
            f.close()
        if self.backend == "tensorboard":
            self.logger.experiment.close()
        elif self.backend == "wandb":
            self.logger.experiment.finish()


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, f"{name}."))
        else:
            out[name] = v
    return out
