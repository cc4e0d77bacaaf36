"""``export.*``: the small result folder a finished run leaves (the reproduction sweep's unit, ``conf/repro/``).

A run with ``export.dir`` set scores its final policy on ``export.evaluate``
(every episode of each ``dataset/split``, with humans), scores each saved
policy on the first ``export.curve_episodes`` episodes of ``export.curve_split``
(its learning curve), and copies what a table needs into ``export.dir``
(``falcon/cli/train_export.py``). A run whose folder already holds
``done.json`` is skipped, so a sweep resumes where it stopped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from falcon.errors import FalconInputError

SPLITS = ("train", "val", "test")


@dataclass
class ExportConfig:
    """Where a finished run's results go and how they are scored (``falcon/cli/train_export.py``)."""

    dir: str | None = None  # the result folder (None: no export); done.json in it marks the run finished and skipped
    evaluate: list = field(default_factory=list)  # DATASET/SPLIT pairs the final policy is scored on, every episode
    seed: int = 0  # env and torch seed of those evaluations (the same episodes and crowds for every run)
    num_envs: int = 8  # sub-environments of the evaluations
    curve_split: str = "val"  # split of the learning curve (the dataset is env.dataset's)
    curve_episodes: int = 0  # score every saved policy on the first N episodes of curve_split (0: no curve)
    max_policy_mib: float = 2.0  # the final policy checkpoint is copied in when at most this large
    env: dict = field(default_factory=dict)  # EnvConfig fields of the evaluations (falcon-eval's env.*); env.data_dir is the run's


def validate_export(e: ExportConfig) -> None:
    """One clear line for an impossible ``export.*`` value."""

    def bad(key, value, accepted):
        return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path="training config",
                                field=f"export.{key}")

    if e.dir is not None and (not isinstance(e.dir, str) or not e.dir.strip()):
        raise bad("dir", e.dir, "a folder path or null")
    if not isinstance(e.evaluate, list):
        raise bad("evaluate", e.evaluate, "a list of DATASET/SPLIT, e.g. [social-proc-home/test]")
    for entry in e.evaluate:
        dataset, _, split = str(entry).rpartition("/")
        if not dataset or split not in SPLITS:
            raise bad("evaluate", entry, f"DATASET/SPLIT with SPLIT one of {' | '.join(SPLITS)}")
    if e.curve_split not in SPLITS:
        raise bad("curve_split", e.curve_split, " | ".join(SPLITS))
    for key in ("seed", "curve_episodes"):
        value = getattr(e, key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise bad(key, value, "an integer >= 0")
    if isinstance(e.num_envs, bool) or not isinstance(e.num_envs, int) or e.num_envs < 1:
        raise bad("num_envs", e.num_envs, "an integer >= 1")
    if isinstance(e.max_policy_mib, bool) or not isinstance(e.max_policy_mib, (int, float)) or e.max_policy_mib < 0:
        raise bad("max_policy_mib", e.max_policy_mib, "MiB >= 0")
    if not isinstance(e.env, dict):
        raise bad("env", e.env, "a mapping of env fields, e.g. {max_steps: 500}")
    if e.dir is None and (e.evaluate or e.curve_episodes):
        raise bad("dir", e.dir, "a folder for the results of export.evaluate / export.curve_episodes")
