"""``viz=rerun`` for training: a per-batch callback feeding :class:`RerunRecorder`.

Each collected batch's rows ``env_indices`` are written to chunk files
``<run_dir>/<stem>.KKKK.rrd`` of ``episodes_per_file`` episodes each (``file``
names the stem), each closed as soon as its episodes end, so a killed run's
finished chunks stay readable; a resumed run starts after the chunks already
there and never overwrites them. When the run trains a trajectory head, its
predicted futures are computed on the same sequences (no gradient) and drawn
beside the true ones.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.modules import set_recurrent_mode

from falcon.errors import FalconInputError
from falcon.viz.rerun_stream import RerunRecorder, next_free_episode

OPTIONS = {
    "file": "debug.rrd",  # name inside the run folder; the chunks are debug.0000.rrd, debug.0001.rrd, ...
    "env_indices": [0],  # sub-environments to record
    "max_episodes": 20,  # episodes written in all, over resumes too (~70 kB per step at 128²)
    "every": 1,  # record every n-th collected batch
    "episodes_per_file": 1,  # episodes per chunk file (each closed, readable, once its episodes end)
}


class RerunTrainingStream:
    """Writes chosen sub-environments of every ``every``-th batch to chunked ``.rrd`` files (see the module docstring)."""

    def __init__(self, options: dict, run_dir: Path):
        unknown = sorted(set(options) - set(OPTIONS))
        if unknown:
            raise FalconInputError(f"unknown option(s) {unknown}; accepted: {sorted(OPTIONS)}", field="viz.options")
        self.options = {**OPTIONS, **options}
        for name in ("every", "episodes_per_file"):
            value = self.options[name]
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise FalconInputError(f"invalid value {value!r}; accepted: an integer >= 1", field=f"viz.options.{name}")
        self.path = Path(run_dir) / str(self.options["file"])
        self.env_indices = [int(i) for i in self.options["env_indices"]]
        self.recorder: RerunRecorder | None = None
        self._calls = 0

    def __call__(self, batch: TensorDictBase, info: dict) -> None:
        self._calls += 1
        if (self._calls - 1) % self.options["every"]:
            return
        trainer = info["trainer"]
        if self.recorder is None:
            bad = [i for i in self.env_indices if not 0 <= i < batch.shape[0]]
            if bad:
                raise FalconInputError(f"env indices {bad} outside 0..{batch.shape[0] - 1}", field="viz.options.env_indices")
            per_file, cap = self.options["episodes_per_file"], self.options["max_episodes"]
            first = next_free_episode(self.path, per_file)  # (a resumed run: after the chunks already written)
            self.recorder = RerunRecorder(self.path, trainer.env, env_indices=range(len(self.env_indices)),
                                          max_episodes=None if cap is None else max(0, cap - first),
                                          episodes_per_file=per_file, first_episode=first)
        rows = batch[self.env_indices].clone(False)
        heads = getattr(trainer, "aux_heads", None)
        if heads is not None and "trajectory" in heads:
            with torch.no_grad(), set_recurrent_mode(True):
                trainer.net.trunk(rows)
                heads["trajectory"](rows)
        self.recorder.log_rollout(rows)

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()


def make_rerun_stream(options: dict, run_dir: Path) -> RerunTrainingStream:
    """Factory named by ``viz.name=rerun`` (see ``falcon/trainer/callbacks.py``)."""
    return RerunTrainingStream(options, run_dir)
