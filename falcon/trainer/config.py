"""The typed schema of a training run, registered in Hydra's ConfigStore.

Every default is written once, in a schema field with its comment (here, or
in the group's own schema: :class:`~falcon.envs.config.EnvConfig`,
:class:`~falcon.envs.transforms.reward_config.RewardConfig`,
:class:`~falcon.auxiliary.config.AuxConfig`); the schemas are also built from
Python without Hydra. A ``conf/`` YAML holds only what it changes: a group
option what differs from the schema, an experiment what differs from the
groups it picks (tests/test_config_defaults.py keeps it so).
:func:`validate_config` checks every choice and range before any work starts
and raises one :class:`~falcon.errors.FalconInputError` naming the key and
the accepted values.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import MISSING, DictConfig, OmegaConf

from falcon import pretrained
from falcon.auxiliary.config import AuxConfig
from falcon.envs.config import EnvConfig
from falcon.envs.transforms.stack import RewardConfig
from falcon.errors import FalconInputError
from falcon.evaluation.runner import DEFAULT_ACTIONS
from falcon.losses.socialnav_ppo import VALUE_LOSSES, PPOCoefficients
from falcon.trainer.export_config import ExportConfig, validate_export
from falcon.trainer.imitation_config import ImitationConfig, validate_imitation

SCHEMA_NAME = "falcon_train_schema"
LOGGER_BACKENDS = {"csv": None, "tensorboard": "tensorboard", "wandb": "wandb"}  # backend -> package it needs
COLLECTOR_BACKENDS = {"local": None, "multiprocess": None, "ray": "ray"}  # backend -> package it needs
ALGORITHMS = {"ppo": "falcon/trainer/ppo_loop.py", "dagger": "falcon/trainer/imitation.py"}  # algorithm -> its trainer
LR_DECAYS = {"none": "the learning rate stays trainer.lr", "linear": "trainer.lr x (1 - frames / total_frames), 0 at the end (habitat-baselines' use_linear_lr_decay)"}
POLICY_LAGS = {0: "collect, then update", 1: "collect the next batch during the update, with the weights before it"}


@dataclass
class ModelConfig:
    """Policy network (SPEC §5); sizes not named here come from the env's specs."""

    variant: str = "falcon_mini"  # tiny | falcon_mini | falcon (falcon/modules/variants.py)
    overrides: dict = field(default_factory=dict)  # PolicyVariant fields to change, e.g. {hidden_size: 256}
    precision: str = "fp32"  # depth-encoder compute: fp32 | bf16 (autocast, fp32 weights; fast on CPUs with AMX)
    small_map_convs: bool = True  # ResNet convs on maps of <= 4 cells as one dense GEMM, same function (falcon/modules/small_map_conv.py)
    channels_last_pool: bool = True  # the ResNet stem's max-pool in channels-last memory, same function (falcon/modules/resnet.py)
    channels_last_cnn: bool = True  # the small CNN's convs in channels-last memory on the CPU, same function (falcon/modules/visual_encoder.py)
    encoder_chunk_mib: float | None = 2048.0  # depth-encoder calls of at most this many MiB of feature maps, a larger batch in pieces, same function (falcon/modules/visual_encoder.py); null: one call
    segment_lstm: bool = True  # the trunk LSTM over a training batch as one fused call per group of episode segments (not torchrl's packed sequence), same latent (falcon/modules/segment_lstm.py)


#: what validation can score beside the trained policy: the policy init_from loaded, the oracle baselines
VALIDATION_BASELINES = ("start", "astar", "orca")


@dataclass
class ValidationConfig:
    """Episodes scored on a held-out split at the end of training (SPEC §8 metrics)."""

    episodes: int = 0  # episodes to score at the end of training (0 = skip validation)
    split: str = "val"  # dataset split of the validation episodes
    num_envs: int = 4  # sub-environments of the validation env
    humans: bool | None = None  # None: as env.humans; false scores human-free episodes
    deterministic: bool = DEFAULT_ACTIONS == "argmax"  # true: greedy (argmax) actions; false: sampled (Habitat's, falcon-eval's)
    random_baseline: bool = True  # also score a uniformly random policy on the same episodes
    baselines: list = field(default_factory=list)  # also score these on the same episodes: start (init_from's policy) | astar | orca


@dataclass
class TrainerConfig:
    """PPO (SPEC §7; the authors' values are the defaults)."""

    total_frames: int = 15_000_000  # env steps summed over sub-environments
    rollout_length: int = 128  # T, steps per sub-env per update; frames_per_batch = num_envs * T
    ppo_epochs: int = 2  # passes over each batch
    num_minibatches: int = 2  # minibatches per epoch, split along the sub-env axis (whole sequences)
    lr: float = 2.5e-4  # Adam learning rate
    lr_decay: str = "none"  # none | linear: lr x (1 - frames / total_frames) at each update (LR_DECAYS)
    adam_eps: float = 1e-5  # Adam epsilon
    fused_adam: bool = True  # Adam's fused kernel (one pass over all parameters, same rule); false: torch's default
    max_grad_norm: float = 0.2  # gradient-norm clip
    gamma: float = 0.99  # discount per step
    gae_lambda: float = 0.95  # GAE λ
    clip_epsilon: float = PPOCoefficients.clip_epsilon  # PPO ratio clip
    critic_coeff: float = PPOCoefficients.critic_coeff  # value-loss coefficient
    entropy_coeff: float = PPOCoefficients.entropy_coeff  # entropy-bonus coefficient
    beta_main: float = PPOCoefficients.beta_main  # β_main, weight of the PPO loss in L_total
    normalize_advantage: bool = PPOCoefficients.normalize_advantage  # the release does not normalise advantages
    value_loss: str = PPOCoefficients.value_loss  # clipped_mse (the release's, habitat-baselines' PPO) | smooth_l1 (torchrl's default): falcon/losses/socialnav_ppo.py VALUE_LOSSES
    critic_warmup_updates: int = 0  # first updates in which only the critic and aux heads learn, the actor and trunk frozen (PIRLNav's critic-only phase for a start learned by imitation)
    checkpoint_every: int = 50  # updates between checkpoints; the envs are reset there (exact resume)
    policy_lag: int = 0  # updates between a batch's behaviour weights and the learner's: 0 collects, then updates; 1 collects the next batch during the update (falcon/trainer/collection/overlap.py)
    keep_full_checkpoints: int = 2  # full checkpoints kept, >= 2 (a corrupt newest one falls back to the one before; policy checkpoints are all kept)
    device: str = "cpu"  # torch device of the networks and the update
    num_threads: int | None = None  # torch intra-op threads of the learner (None: torch's default; with policy_lag=1 half the cores, the collection has the rest)
    reuse_freed_memory: bool = False  # glibc malloc keeps freed blocks for reuse: faster updates, keeps its footprint (falcon/trainer/allocator.py)
    free_memory_slack_mib: float | None = 64.0  # RSS may pass the footprint after update 2 by this much, then malloc's free pages go back to the kernel (falcon/trainer/memory_cap.py); None: never
    validation: ValidationConfig = field(default_factory=ValidationConfig)  # end-of-training scoring


@dataclass
class CollectorConfig:
    """Where the rollouts are collected (falcon/trainer/collection/); the learner stays in the trainer's process."""

    backend: str = "local"  # local (one batched env here) | multiprocess (torchrl MultiSyncCollector) | ray (RayCollector)
    num_workers: int = 1  # worker processes / Ray actors; each steps env.num_envs / num_workers sub-envs (local: 1)
    worker_threads: int = 1  # torch intra-op threads in each worker process (its policy copy runs on the CPU)
    ray_address: str | None = None  # ray: null starts a one-machine cluster on loopback; "auto" or "HOST:PORT" joins one
    ray_num_cpus: int | None = None  # ray, local cluster only: CPUs it offers (null: every core)
    cpus_per_worker: float = 1.0  # ray: CPUs reserved for each worker actor
    max_worker_restarts: int = 3  # multiprocess, ray: dead workers replaced per run; then a stop with a checkpoint


@dataclass
class LoggerConfig:
    """Where the scalars go; ``metrics.jsonl`` in the run dir is always written."""

    backend: str = "csv"  # csv | tensorboard | wandb (offline; needs the wandb package)
    log_every: int = 1  # updates between scalar logs
    progress_bar: bool = True  # tqdm bar with frames, fps and ETA
    project: str = "falcon"  # W&B project name (wandb backend only)


@dataclass
class VizConfig:
    """Debug streams fed from each collected batch."""

    name: str = "none"  # none (no stream); streams are registered in falcon/trainer/callbacks.py VIZ_FACTORIES
    options: dict = field(default_factory=dict)  # options of the chosen stream


@dataclass
class TrainConfig:
    """One training run: ``falcon-train experiment=NAME [key=value ...]``."""

    name: str = MISSING  # experiment name (set by experiment/*.yaml); names the run dir
    label: str | None = None  # the run's row label in falcon-report tables, e.g. "Falcon (all)" (None: the name)
    table_row: int | None = None  # the row's place in falcon-report tables, Table II order (None: after the numbered rows)
    seed: int = 0  # seed of python / numpy / torch and of the env
    algorithm: str = "ppo"  # ppo (RL) | dagger (imitation of the A* oracle, the imitation section)
    resume: bool = False  # continue from the newest full checkpoint in this run's dir
    resume_allow_changes: list = field(default_factory=list)  # with resume: config keys (or sections) that may differ from the saved run's, e.g. [trainer.lr]
    init_from: str | None = None  # policy checkpoint to start from: a path, pretrained:NAME (falcon/pretrained/) or pretrained:auto
    reset_critic: bool = True  # with init_from: keep a fresh critic head (the release resets it)
    env: EnvConfig = field(default_factory=EnvConfig)  # the SocialNav env (falcon/envs/config.py)
    reward: RewardConfig = field(default_factory=RewardConfig)  # SPEC §4 weights (falcon/envs/transforms/reward_config.py)
    model: ModelConfig = field(default_factory=ModelConfig)  # the policy network
    aux: AuxConfig = field(default_factory=AuxConfig)  # auxiliary heads and losses (falcon/auxiliary/config.py)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)  # PPO and the run's schedule
    imitation: ImitationConfig = field(default_factory=ImitationConfig)  # DAgger's β schedule, algorithm=dagger only (falcon/trainer/imitation_config.py)
    collector: CollectorConfig = field(default_factory=CollectorConfig)  # where rollouts are collected
    logger: LoggerConfig = field(default_factory=LoggerConfig)  # where scalars go
    viz: VizConfig = field(default_factory=VizConfig)  # debug stream
    export: ExportConfig = field(default_factory=ExportConfig)  # the finished run's small result folder (falcon/trainer/export_config.py)


def register_configs() -> None:
    """Stores :class:`TrainConfig` as ``falcon_train_schema`` (the first entry of conf/config.yaml's defaults)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=SCHEMA_NAME, node=TrainConfig)


def to_train_config(cfg: DictConfig | TrainConfig | dict) -> TrainConfig:
    """A :class:`TrainConfig` object from a composed Hydra config (or a dict of overrides)."""
    if isinstance(cfg, TrainConfig):
        return cfg
    base = OmegaConf.structured(TrainConfig)
    try:
        merged = OmegaConf.merge(base, cfg)
        return OmegaConf.to_object(merged)
    except Exception as err:  # OmegaConf's validation errors name the key; keep them to one line
        raise FalconInputError(str(err).strip().splitlines()[0], path="training config") from None


def is_config_key(cfg: TrainConfig, dotted: str) -> bool:
    """Whether ``dotted`` names a field or section of ``cfg`` (``trainer.lr``, ``env``; anything below a dict field)."""
    node: Any = cfg
    for part in dotted.split("."):
        if isinstance(node, dict):
            return True
        if not dataclasses.is_dataclass(node) or part not in {f.name for f in dataclasses.fields(node)}:
            return False
        node = getattr(node, part)
    return True


def _bad(key: str, value: Any, accepted: str) -> FalconInputError:
    return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path="training config", field=key)


def _positive_int(key: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise _bad(key, value, "an integer >= 1")


def _number(key: str, value: Any, low: float, high: float, low_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and (value > low if low_open else value >= low) and value <= high
    if not ok:
        raise _bad(key, value, f"a number in {'(' if low_open else '['}{low}, {high}]")


def validate_collector(c: CollectorConfig, num_envs: int) -> None:
    """Checks the ``collector`` section against ``env.num_envs`` (each worker gets an equal share of sub-envs)."""
    if c.backend not in COLLECTOR_BACKENDS:
        raise _bad("collector.backend", c.backend, " | ".join(COLLECTOR_BACKENDS))
    package = COLLECTOR_BACKENDS[c.backend]
    if package and importlib.util.find_spec(package) is None:
        raise _bad("collector.backend", c.backend, f"a backend whose package is installed ('{package}' is not: "
                   "pip install 'falcon-socialnav[ray]', or use collector=local / collector=multiprocess)")
    _positive_int("collector.num_workers", c.num_workers)
    if c.backend == "local" and c.num_workers != 1:
        raise _bad("collector.num_workers", c.num_workers,
                   "1 with collector.backend=local (choose collector=multiprocess or collector=ray for more workers)")
    if num_envs % c.num_workers:
        raise _bad("collector.num_workers", c.num_workers,
                   f"a divisor of env.num_envs ({num_envs}): every worker steps an equal share of the sub-envs")
    _positive_int("collector.worker_threads", c.worker_threads)
    if c.ray_address is not None and (not isinstance(c.ray_address, str) or not c.ray_address.strip()):
        raise _bad("collector.ray_address", c.ray_address, 'null (start a local cluster), "auto" or "HOST:PORT"')
    if c.ray_num_cpus is not None:
        _positive_int("collector.ray_num_cpus", c.ray_num_cpus)
    _number("collector.cpus_per_worker", c.cpus_per_worker, 0.0, float("inf"), low_open=True)
    if not isinstance(c.max_worker_restarts, int) or isinstance(c.max_worker_restarts, bool) or c.max_worker_restarts < 0:
        raise _bad("collector.max_worker_restarts", c.max_worker_restarts, "an integer >= 0")


def validate_config(cfg: TrainConfig) -> TrainConfig:
    """Checks every choice and range of ``cfg``; raises one :class:`FalconInputError` on the first bad key."""
    from falcon.envs.transforms.stack import build_reward_transforms
    from falcon.auxiliary.registry import aux_head_names
    from falcon.modules.variants import get_variant
    from falcon.modules.visual_encoder import PRECISIONS

    if not isinstance(cfg.name, str) or not cfg.name:
        raise _bad("name", cfg.name, "a non-empty experiment name (choose experiment=...)")
    if cfg.table_row is not None:
        _positive_int("table_row", cfg.table_row)
    if cfg.algorithm not in ALGORITHMS:
        raise _bad("algorithm", cfg.algorithm, " | ".join(ALGORITHMS))
    cfg.env.validate()
    build_reward_transforms(cfg.reward)  # checks every weight
    get_variant(cfg.model.variant, **dict(cfg.model.overrides))
    if cfg.model.precision not in PRECISIONS:
        raise _bad("model.precision", cfg.model.precision, f"one of {list(PRECISIONS)}")
    if cfg.model.encoder_chunk_mib is not None:
        _number("model.encoder_chunk_mib", cfg.model.encoder_chunk_mib, 0.0, float("inf"), low_open=True)
    heads = list(cfg.aux.heads)
    names = aux_head_names()
    if any(h not in names for h in heads) or len(set(heads)) != len(heads):
        raise _bad("aux.heads", heads, f"distinct names from {list(names)} (falcon/auxiliary/registry.py)")
    _number("aux.beta_aux", cfg.aux.beta_aux, 0.0, float("inf"))
    unknown = sorted(set(cfg.aux.loss_kwargs) - set(heads))
    if unknown:
        raise _bad("aux.loss_kwargs", unknown, f"options of the chosen heads {heads}")
    t = cfg.trainer
    for key in ("total_frames", "rollout_length", "ppo_epochs", "num_minibatches", "checkpoint_every",
                "keep_full_checkpoints"):
        _positive_int(f"trainer.{key}", getattr(t, key))
    if t.num_minibatches > cfg.env.num_envs:
        raise _bad("trainer.num_minibatches", t.num_minibatches,
                   f"at most env.num_envs ({cfg.env.num_envs}): minibatches split whole sequences along the sub-envs")
    _number("trainer.lr", t.lr, 0.0, 1.0, low_open=True)
    _number("trainer.adam_eps", t.adam_eps, 0.0, 1.0, low_open=True)
    _number("trainer.max_grad_norm", t.max_grad_norm, 0.0, float("inf"), low_open=True)
    _number("trainer.gamma", t.gamma, 0.0, 1.0)
    _number("trainer.gae_lambda", t.gae_lambda, 0.0, 1.0)
    _number("trainer.clip_epsilon", t.clip_epsilon, 0.0, 1.0, low_open=True)
    for key in ("critic_coeff", "entropy_coeff", "beta_main"):
        _number(f"trainer.{key}", getattr(t, key), 0.0, float("inf"))
    if t.value_loss not in VALUE_LOSSES:
        raise _bad("trainer.value_loss", t.value_loss, " | ".join(f"{name} ({what})" for name, what in VALUE_LOSSES.items()))
    if isinstance(t.critic_warmup_updates, bool) or not isinstance(t.critic_warmup_updates, int) or t.critic_warmup_updates < 0:
        raise _bad("trainer.critic_warmup_updates", t.critic_warmup_updates, "an integer >= 0")
    if t.lr_decay not in LR_DECAYS:
        raise _bad("trainer.lr_decay", t.lr_decay, " | ".join(f"{name} ({what})" for name, what in LR_DECAYS.items()))
    if type(t.policy_lag) is not int or t.policy_lag not in POLICY_LAGS:
        raise _bad("trainer.policy_lag", t.policy_lag, " | ".join(f"{lag} ({why})" for lag, why in POLICY_LAGS.items()))
    if t.num_threads is not None:
        _positive_int("trainer.num_threads", t.num_threads)
    if t.free_memory_slack_mib is not None:
        _number("trainer.free_memory_slack_mib", t.free_memory_slack_mib, 0.0, float("inf"), low_open=True)
    if not (t.device == "cpu" or t.device.startswith("cuda")):
        raise _bad("trainer.device", t.device, "cpu | cuda | cuda:N")
    if t.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise _bad("trainer.device", t.device, "cpu (torch sees no CUDA device here: "
                       f"torch {torch.__version__}, CUDA build {torch.version.cuda})")
    v = t.validation
    if not isinstance(v.episodes, int) or v.episodes < 0:
        raise _bad("trainer.validation.episodes", v.episodes, "an integer >= 0 (0 = skip)")
    _positive_int("trainer.validation.num_envs", v.num_envs)
    unknown = [b for b in v.baselines if b not in VALIDATION_BASELINES] if isinstance(v.baselines, list) else [v.baselines]
    if unknown:
        raise _bad("trainer.validation.baselines", unknown[0], f"a list of {' | '.join(VALIDATION_BASELINES)}")
    if "start" in v.baselines and cfg.init_from is None:
        raise _bad("trainer.validation.baselines", "start", "start only with init_from set (the policy the run starts from)")
    if cfg.logger.backend not in LOGGER_BACKENDS:
        raise _bad("logger.backend", cfg.logger.backend, " | ".join(LOGGER_BACKENDS))
    package = LOGGER_BACKENDS[cfg.logger.backend]
    if package and importlib.util.find_spec(package) is None:
        raise _bad("logger.backend", cfg.logger.backend, f"a backend whose package is installed ('{package}' is not: "
                   f"pip install {package}, or use logger=csv)")
    _positive_int("logger.log_every", cfg.logger.log_every)
    validate_collector(cfg.collector, cfg.env.num_envs)
    validate_export(cfg.export)
    validate_imitation(cfg)
    from falcon.trainer.callbacks import VIZ_FACTORIES

    if cfg.viz.name not in VIZ_FACTORIES:
        raise _bad("viz.name", cfg.viz.name, " | ".join(VIZ_FACTORIES))
    from falcon.trainer.checkpoint import MIN_KEEP_FULL

    if t.keep_full_checkpoints < MIN_KEEP_FULL:
        raise _bad("trainer.keep_full_checkpoints", t.keep_full_checkpoints,
                   f"an integer >= {MIN_KEEP_FULL} (a corrupt newest full checkpoint falls back to the one before)")
    allowed = cfg.resume_allow_changes
    if not isinstance(allowed, list) or not all(isinstance(k, str) and is_config_key(cfg, k) for k in allowed):
        raise _bad("resume_allow_changes", allowed, "a list of config keys or sections, e.g. [trainer.lr, env]")
    if pretrained.is_pretrained(cfg.init_from):  # a shipped start: known, and of this run's model shape
        pretrained.resolve(cfg.init_from, cfg.model.variant, cfg.env.resolution, cfg.model.overrides)
    elif cfg.init_from is not None and not Path(cfg.init_from).is_file():
        raise _bad("init_from", cfg.init_from, "the path of an existing policy checkpoint (policy_*.pt), "
                   f"{pretrained.PREFIX}NAME (a shipped start: {', '.join(pretrained.names()) or 'none'}), "
                   f"{pretrained.PREFIX}{pretrained.AUTO}, or null")
    return cfg
