"""``falcon-eval``: run a policy over every episode of a split once and write its scores.

Hydra-style ``key=value`` overrides (parsed with OmegaConf against a typed schema)::

    falcon-eval policy=astar dataset=social-proc-home split=test seed=0
    falcon-eval policy=orca dataset=social-proc-hall num_envs=8 out=results/orca-hall-s0
    falcon-eval policy=runs/falcon/checkpoints/policy_final.pt name=Falcon env.resolution=64

Writes ``OUT/episodes.jsonl`` (one line per episode: SPEC §8 metrics, episode id,
human count, each SPEC §4 reward term summed over the episode as ``reward_<term>``, ...), ``OUT/summary.json`` (mean, std, n per metric and the run's
meta) and, with ``record=true``, ``OUT/trajectories.npz`` for the encounter
gallery; prints the run's table. ``falcon-report table OUT...`` aggregates runs.
Bad input (an unknown policy, dataset or key, an empty split, a checkpoint of
another model shape, an ``out`` folder that cannot be written) prints one line
and exits 2; ``out`` is checked before the evaluation starts.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import MISSING, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from falcon.cli.out_folder import writable_folder, write_failed
from falcon.errors import FalconInputError
from falcon.evaluation.runner import DEFAULT_ACTIONS, check_actions

log = logging.getLogger("falcon.eval")

BASELINE_RESOLUTION = 8  # pixels: depth rendered for the oracle baselines, which do not read it


@dataclass
class EvalCliConfig:
    """Options of ``falcon-eval`` (every one a ``key=value`` override)."""

    policy: str = MISSING  # astar | orca | pretrained:NAME (a shipped start) | path of a policy checkpoint (*.pt)
    dataset: str = "social-proc-home"  # built-in dataset name or a *.json.gz episode file (needs env.scenes_dir)
    split: str = "test"  # train | val | test
    seed: int = 0  # env seed (crowd randomness) and torch seed; same seed -> same numbers
    num_envs: int = 8  # sub-environments stepped together
    actions: str = DEFAULT_ACTIONS  # a learned policy's actions: sampled (Habitat's convention) | argmax (the mode)
    max_episodes: int | None = None  # evaluate only the first N episodes (None: every episode of the split)
    out: str | None = None  # result folder (default outputs/eval/<policy>_<dataset>_<split>_seed<seed>)
    name: str | None = None  # method name in tables (default: A*, ORCA, or the training run's name)
    record: bool = False  # also write trajectories.npz (robot and human tracks) for the encounter gallery
    progress: bool = True  # show a progress bar
    env: dict[str, Any] = field(default_factory=dict)  # other EnvConfig fields, e.g. env.resolution=64 env.humans=false
    # (default resolution: the checkpoint's training one where found; 8 px for astar/orca, which ignore depth)


USAGE = (
    "usage: falcon-eval policy=<astar|orca|pretrained:NAME|PATH.pt> [dataset=NAME] [split=test] [seed=0] [num_envs=8]\n"
    "                   [actions=sampled|argmax] [max_episodes=N] [out=DIR] [name=METHOD] [record=true]\n"
    "                   [env.KEY=VALUE ...]\n"
)


def parse_overrides(argv: list[str]) -> EvalCliConfig:
    """``key=value`` strings -> a validated :class:`EvalCliConfig`."""
    bad = [a for a in argv if "=" not in a or a.startswith("-")]
    if bad:
        raise FalconInputError(f"expected key=value overrides, got {bad[0]!r}; keys: "
                               f"{', '.join(f.name for f in dataclasses.fields(EvalCliConfig))}", path="falcon-eval")
    schema = OmegaConf.structured(EvalCliConfig)
    try:
        cfg = OmegaConf.merge(schema, OmegaConf.from_dotlist(list(argv)))
        if OmegaConf.is_missing(cfg, "policy"):
            raise FalconInputError("is required: astar | orca | pretrained:NAME | the path of a policy checkpoint",
                                   path="falcon-eval", field="policy")
        return OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or "?"
        first = str(err).strip().splitlines()[0]
        raise FalconInputError(first, path="falcon-eval", field=key) from None


def env_config(cfg: EvalCliConfig):
    """The :class:`~falcon.envs.config.EnvConfig` of the evaluation (sequential episode order)."""
    from falcon.envs.config import EnvConfig

    names = {f.name for f in dataclasses.fields(EnvConfig)}
    fixed = {"dataset", "split", "num_envs", "episode_order", "max_episodes"}
    unknown = sorted(set(cfg.env) - names)
    if unknown:
        raise FalconInputError(f"unknown key(s) {unknown}; accepted: {sorted(names - fixed)}", path="falcon-eval",
                               field=f"env.{unknown[0]}")
    clash = sorted(set(cfg.env) & fixed)
    if clash:
        raise FalconInputError(f"set {clash[0]} at the top level ({clash[0]}=...), not under env", path="falcon-eval",
                               field=f"env.{clash[0]}")
    return EnvConfig(dataset=cfg.dataset, split=cfg.split, num_envs=cfg.num_envs, episode_order="sequential",
                     max_episodes=cfg.max_episodes, **cfg.env).validate()


def default_out(cfg: EvalCliConfig) -> Path:
    policy = cfg.policy if cfg.policy in ("astar", "orca") else Path(cfg.policy.replace(":", "-")).stem
    dataset = Path(cfg.dataset).name.removesuffix(".json.gz")
    return Path("outputs") / "eval" / f"{policy}_{dataset}_{cfg.split}_seed{cfg.seed}"


def run(cfg: EvalCliConfig, argv: list[str] | None = None) -> dict:
    """Evaluate and write the result files; returns the summary. ``argv`` is recorded in the meta."""
    import torch

    from falcon.envs.make_env import make_env
    from falcon.evaluation.files import write_results
    from falcon.evaluation.policies import check_policy_spec, checkpoint_env_hints, is_baseline, load_policy
    from falcon.evaluation.runner import evaluate
    from falcon.evaluation.summary import format_summary, summarize

    check_policy_spec(cfg.policy)
    if cfg.num_envs < 1:
        raise FalconInputError(f"must be >= 1, got {cfg.num_envs}", path="falcon-eval", field="num_envs")
    check_actions(cfg.actions, path="falcon-eval")
    if is_baseline(cfg.policy) and "resolution" not in cfg.env:
        # The oracle baselines never read the depth image: render the smallest one (metrics do not depend on it).
        cfg.env = {**cfg.env, "resolution": BASELINE_RESOLUTION}
    if not is_baseline(cfg.policy):
        # the env the policy was trained in: its resolution, sensors and action type, unless given
        hints = {k: v for k, v in checkpoint_env_hints(cfg.policy).items() if k not in cfg.env}
        for key, value in hints.items():
            log.info("using the checkpoint's env.%s=%s (override with env.%s=...)", key, value, key)
        cfg.env = {**cfg.env, **hints}
    env_cfg = env_config(cfg)
    out = Path(cfg.out) if cfg.out else default_out(cfg)
    with writable_folder(out, field="out"):  # before the work: an unwritable out= fails now, in one line
        torch.manual_seed(cfg.seed)
        start = time.perf_counter()
        env = make_env(env_cfg, seed=cfg.seed)
        loaded = load_policy(cfg.policy, env, name=cfg.name)
        for transform in loaded.env_transforms:
            env.append_transform(transform)
        result = evaluate(env, loaded.module, num_episodes=cfg.max_episodes, record=cfg.record,
                          progress=cfg.progress, actions=cfg.actions)
        seconds = time.perf_counter() - start
        meta = {
            "method": loaded.method, "policy": cfg.policy, "kind": loaded.kind, "dataset": cfg.dataset,
            "split": cfg.split, "seed": cfg.seed, "num_envs": cfg.num_envs, "num_episodes": len(result.records),
            "humans": env_cfg.humans, "env": dict(cfg.env), "seconds": round(seconds, 2), **loaded.meta,
            "actions": "oracle" if is_baseline(cfg.policy) else cfg.actions,
            "command": "falcon-eval " + " ".join(argv or []),
        }
        summary = summarize(result.records, meta)
        print(format_summary(summary))  # first: a failed write below does not lose the table
        try:
            write_results(out, result.records, summary, result.tracks)
        except OSError as err:  # a full disk, a folder gone read-only
            raise write_failed(err, out, field="out") from None
    print(f"results: {out}")
    return summary


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE + "\n" + (__doc__ or ""), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    try:
        run(parse_overrides(argv), argv)
    except FalconInputError as err:
        # One line, even when the message quotes a multi-line library error (torch.load's).
        print("falcon-eval: error: " + " ".join(line.strip() for line in str(err).splitlines() if line.strip()),
              file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
