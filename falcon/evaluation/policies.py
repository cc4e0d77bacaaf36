"""Name → policy for the evaluator: the oracle baselines or a learned policy checkpoint.

``astar`` and ``orca`` build the baselines of :mod:`falcon.baselines` for the
env; anything else is a policy checkpoint path (``policy_*.pt`` or ``full_*.pt``
of :mod:`falcon.checkpoints`), rebuilt from the variant it stores and
sized by the env's specs. A learned policy needs its recurrent-state primer on
the env: :attr:`LoadedPolicy.env_transforms` lists what to append.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from falcon import pretrained
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

#: baseline name -> (method name in tables, module path, class name)
BASELINES = {
    "astar": ("A*", "falcon.baselines.astar", "AStarPolicy"),
    "orca": ("ORCA", "falcon.baselines.orca_policy", "OrcaPolicy"),
}


@dataclass
class LoadedPolicy:
    """A policy ready for :func:`falcon.evaluation.runner.evaluate`."""

    module: object  # a tensordict module writing keys.ACTION
    method: str  # the row name in tables ("A*", "ORCA", the run's name)
    kind: str  # "astar" | "orca" | "checkpoint"
    meta: dict = field(default_factory=dict)  # checkpoint path, variant, training meta
    env_transforms: list = field(default_factory=list)  # transforms to append to the env first (recurrent primer)


def is_baseline(spec: str) -> bool:
    return spec in BASELINES


def checkpoint_file(spec: str) -> Path:
    """The checkpoint file a learned policy spec names: a path, or a shipped ``pretrained:NAME`` start."""
    return pretrained.checkpoint_path(spec) if pretrained.is_pretrained(spec) else Path(spec)


def check_policy_spec(spec: str) -> None:
    """Fail early (before building any env) on a policy that is neither a baseline nor a checkpoint file."""
    if is_baseline(spec):
        return
    if pretrained.is_pretrained(spec):
        checkpoint_file(spec)  # (an unknown start: one line listing the shipped ones)
        return
    path = Path(spec)
    if path.suffix != ".pt" or not path.is_file():
        raise FalconInputError(f"not a baseline and not a checkpoint file (*.pt) on disk; accepted: "
                               f"{' | '.join(BASELINES)}, {pretrained.PREFIX}NAME (a shipped start: "
                               f"{', '.join(pretrained.names()) or 'none'}) or the path of a policy checkpoint",
                               path=spec, field="policy")


def checkpoint_env_hints(path: str | Path) -> dict:
    """Env settings a checkpoint was trained with, where they can be found.

    ``resolution``: a shipped start's card, the training config stored in a
    full checkpoint, else the Hydra config of the run folder
    (``RUN/.hydra/config.yaml`` beside ``RUN/checkpoints/``). ``sensors`` and
    ``action``: what the policy itself records (files from before either
    record neither).
    """
    import torch

    file = checkpoint_file(str(path))
    payload = {}
    try:
        payload = torch.load(file, map_location="cpu", weights_only=True)
    except Exception:  # unreadable files are reported by the checkpoint loader itself
        payload = {}
    payload = payload if isinstance(payload, dict) else {}
    policy = payload.get("policy") if isinstance(payload.get("policy"), dict) else payload
    hints = {k: policy[k] for k in ("sensors", "action") if k in policy}
    if pretrained.is_pretrained(str(path)):
        return {**hints, "resolution": int(pretrained.card(pretrained.name_of(str(path)), field="policy")["resolution"])}
    env = (payload["config"].get("env") or {}) if isinstance(payload.get("config"), dict) else {}
    if not env:
        hydra_cfg = file.resolve().parent.parent / ".hydra" / "config.yaml"
        if hydra_cfg.is_file():
            try:
                env = (yaml.safe_load(hydra_cfg.read_text()) or {}).get("env") or {}
            except yaml.YAMLError:
                env = {}
    return {**hints, **{k: env[k] for k in ("resolution",) if isinstance(env, dict) and k in env}}


def load_policy(spec: str, env, name: str | None = None, baseline_config=None) -> LoadedPolicy:
    """The policy named by ``spec`` (``astar``, ``orca`` or a checkpoint path) for ``env``.

    Raises :class:`FalconInputError` for an unknown name, a missing or foreign
    file, or weights that do not fit the env's specs (another model shape).
    """
    import importlib

    check_policy_spec(spec)
    if is_baseline(spec):
        method, module, cls = BASELINES[spec]
        policy_cls = getattr(importlib.import_module(module), cls)
        policy = policy_cls.from_env(env) if baseline_config is None else policy_cls.from_env(env, cfg=baseline_config)
        return LoadedPolicy(policy, name or method, spec)
    from falcon.checkpoints import build_policy_from_checkpoint, load_policy_checkpoint

    source, spec = spec, checkpoint_file(spec)
    payload = load_policy_checkpoint(spec)
    try:
        net = build_policy_from_checkpoint(spec, env.observation_spec, env.action_spec)
    except FalconInputError as err:
        raise FalconInputError(f"{err} (a checkpoint of another model shape, or trained at another "
                               "env.resolution?)", field="policy") from None
    except TypeError as err:  # a variant dict with fields this version does not know
        raise FalconInputError(f"the stored variant does not fit this version's PolicyVariant ({err})",
                               path=spec, field="variant") from None
    meta = dict(payload.get("meta") or {})
    method = name or meta.get("name") or payload["variant"].get("name", Path(spec).stem)
    net.network.eval()
    return LoadedPolicy(net.policy, str(method), "checkpoint",
                        {"checkpoint": str(Path(spec).resolve()), "variant": payload["variant"].get("name"),
                         "train_meta": meta, **({"start": source} if source != str(spec) else {})},
                        env_transforms=[net.make_primer()])
