"""TEST HELPER: a tiny training run, for tests/test_resume.py.

    python tests/resume_worker.py RUN_DIR RESUME(0|1) KILL_AT ENV(fake|real) [DATA_DIR]

With ``KILL_AT >= 0`` the process sends itself SIGKILL while it holds the
batch of the update that follows ``KILL_AT`` done updates (mid-run, after
collection, before the update): the hardest place to die. ``ENV`` picks the
fake env (tests/fake_socialnav_env.py) or the real SocialNav env on a
one-scene dataset cached in ``DATA_DIR``.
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


def config(resume: bool, env: str = "fake", data_dir: str | None = None):
    cfg = tiny_config("resume", heads=("count", "trajectory"), updates=UPDATES, checkpoint_every=CHECKPOINT_EVERY)
    cfg.resume = resume
    cfg.trainer.lr_decay = "linear"  # the schedule follows the restored frame count
    if env == "real":
        cfg.env.data_dir = data_dir
        cfg.env.extra = {"num_scenes": 1, "episodes_per_scene": 4}
    return cfg


def env_factory(env: str):
    return make_fake_env if env == "fake" else None  # None: the real env (falcon.envs.make_env)


def main() -> None:
    run_dir, resume, kill_at, env = sys.argv[1], sys.argv[2] == "1", int(sys.argv[3]), sys.argv[4]
    data_dir = sys.argv[5] if len(sys.argv) > 5 else None

    def killer(batch, info):
        if info["update"] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    PPOTrainer(config(resume, env, data_dir), run_dir, env_factory=env_factory(env),
               callbacks=[killer] if kill_at >= 0 else []).train()


if __name__ == "__main__":
    main()
