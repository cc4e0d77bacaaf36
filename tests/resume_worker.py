"""TEST HELPER: a tiny training run on the fake env, for tests/test_resume.py.

    python tests/resume_worker.py RUN_DIR RESUME(0|1) KILL_AT

With ``KILL_AT >= 0`` the process sends itself SIGKILL while it holds the
batch of the update that follows ``KILL_AT`` done updates (mid-run, after
collection, before the update): the hardest place to die.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fake_socialnav_env import make_fake_env  # noqa: E402
from trainer_helpers import tiny_config  # noqa: E402

from falcon.trainer.ppo_loop import PPOTrainer  # noqa: E402

UPDATES, CHECKPOINT_EVERY = 7, 2


def config(resume: bool):
    cfg = tiny_config("resume", heads=("count", "trajectory"), updates=UPDATES, checkpoint_every=CHECKPOINT_EVERY)
    cfg.resume = resume
    return cfg


def main() -> None:
    run_dir, resume, kill_at = sys.argv[1], sys.argv[2] == "1", int(sys.argv[3])

    def killer(batch, info):
        if info["update"] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    PPOTrainer(config(resume), run_dir, env_factory=make_fake_env, callbacks=[killer] if kill_at >= 0 else []).train()


if __name__ == "__main__":
    main()
