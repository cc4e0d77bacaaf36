"""``viz=rerun`` for training: a per-batch callback feeding :class:`RerunRecorder`.

Each collected batch's rows ``env_indices`` are written to ``<run_dir>/<file>``;
when the run trains a trajectory head, its predicted futures are computed on the
same sequences (no gradient) and drawn beside the true ones.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.modules import set_recurrent_mode

from falcon.errors import FalconInputError
from falcon.viz.rerun_stream import RerunRecorder

OPTIONS = {
    "file": "debug.rrd",  # file name inside the run folder
    "env_indices": [0],  # sub-environments to record
    "max_episodes": 20,  # episodes written in all (the file grows ~70 kB per step at 128²)
    "every": 1,  # record every n-th collected batch
}


class RerunTrainingStream:
    """Writes chosen sub-environments of every ``every``-th batch to a ``.rrd`` file."""

    def __init__(self, options: dict, run_dir: Path):
        unknown = sorted(set(options) - set(OPTIONS))
        if unknown:
            raise FalconInputError(f"unknown option(s) {unknown}; accepted: {sorted(OPTIONS)}", field="viz.options")
        self.options = {**OPTIONS, **options}
        every = self.options["every"]
        if not isinstance(every, int) or every < 1:
            raise FalconInputError(f"invalid value {every!r}; accepted: an integer >= 1", field="viz.options.every")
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
            self.recorder = RerunRecorder(self.path, trainer.env, env_indices=range(len(self.env_indices)),
                                          max_episodes=self.options["max_episodes"])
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
