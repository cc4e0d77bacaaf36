"""Construction of a training run's parts from a :class:`~falcon.trainer.config.TrainConfig`.

env (batched SocialNavEnv + reward stack + InitTracker + the LSTM primer) →
policy networks sized from the env's specs → auxiliary heads and losses →
the combined PPO + aux loss → Adam over every trainable parameter once.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.envs import EnvBase, InitTracker, TransformedEnv

from falcon import keys
from falcon.envs.config import EnvConfig
from falcon.envs.transforms.stack import RewardConfig
from falcon.errors import FalconInputError
from falcon.trainer.config import TrainConfig

log = logging.getLogger(__name__)

#: ``(env_cfg, reward_cfg, seed) -> env``, the signature of ``falcon.envs.make_env.make_env``
EnvFactory = Callable[[EnvConfig, RewardConfig, int], EnvBase]


def default_env_factory(env_cfg: EnvConfig, reward_cfg: RewardConfig, seed: int) -> EnvBase:
    """The real SocialNav env (imported lazily: dataset building is heavy)."""
    from falcon.envs.make_env import make_env

    return make_env(env_cfg, reward_cfg, seed)


@dataclass
class TrainingParts:
    """Everything the PPO loop drives."""

    env: EnvBase  # batched training env (InitTracker and the recurrent primer appended)
    net: object  # falcon.modules.actor_critic.PolicyModules
    collect_policy: TensorDictSequential  # trunk + critic head + sampling actor: one trunk pass per step
    aux_heads: nn.ModuleDict  # training-only heads (empty for PointNav / SCP runs)
    loss: nn.Module  # falcon.losses.socialnav_ppo.SocialNavLoss
    optimizer: torch.optim.Optimizer

    def parameters(self) -> list[nn.Parameter]:
        """Trainable parameters of policy and aux heads, each once (what the optimizer steps)."""
        seen, out = set(), []
        for module in (self.net.network, self.aux_heads):
            for p in module.parameters():
                if p.requires_grad and id(p) not in seen:
                    seen.add(id(p))
                    out.append(p)
        return out


def with_policy_transforms(env: EnvBase, net) -> EnvBase:
    """Appends InitTracker (if the env lacks ``is_init``) and the trunk's recurrent-state primer."""
    if not isinstance(env, TransformedEnv):
        env = TransformedEnv(env)
    if keys.IS_INIT not in env.observation_spec.keys():
        env.append_transform(InitTracker())
    env.append_transform(net.make_primer())
    return env


def build_env(env_cfg: EnvConfig, reward_cfg: RewardConfig, seed: int, env_factory: EnvFactory | None = None) -> EnvBase:
    """The batched env from ``env_factory`` (default: :func:`falcon.envs.make_env.make_env`)."""
    return (env_factory or default_env_factory)(env_cfg, reward_cfg, seed)


def _human_sizes(env: EnvBase) -> tuple[int, int]:
    """(M, H) from the env's privileged ``human_future`` spec ``(B, M, H, 2)``."""
    spec = env.observation_spec
    if keys.HUMAN_FUTURE not in spec.keys(include_nested=True):
        raise FalconInputError(f"the env has no {keys.HUMAN_FUTURE!r} observation; auxiliary heads need it",
                               field="aux.heads")
    shape = spec[keys.HUMAN_FUTURE].shape
    return int(shape[-3]), int(shape[-2])


def build_aux(cfg: TrainConfig, env: EnvBase, latent_size: int) -> tuple[nn.ModuleDict, dict]:
    """The configured aux heads (sized from the env's specs) and ``{name: (head, loss)}``, from the registry."""
    from falcon.auxiliary.registry import HeadSizes, build_aux_heads, build_aux_loss, check_env_keys

    names = list(cfg.aux.heads)
    if not names:
        return nn.ModuleDict(), {}
    max_humans, horizon = _human_sizes(env)
    a = cfg.aux
    heads = build_aux_heads(names, latent_size, max_humans=max_humans, horizon=horizon, num_sectors=a.num_sectors,
                            hidden_size=a.hidden_size, num_heads=a.num_heads)
    sizes = HeadSizes(latent_size, max_humans, horizon, a.hidden_size, a.num_heads, a.num_sectors)
    observed = env.observation_spec.keys(include_nested=True, leaves_only=True)
    aux = {}
    for name in names:
        loss = build_aux_loss(name, sizes, a.loss_kwargs.get(name, {}))
        check_env_keys(name, heads[name], loss, observed)
        aux[name] = (heads[name], loss)
    return heads, aux


def build_loss(net, aux: dict, t, beta_aux: float):
    """The training objective over ``net`` and the ``aux`` (head, loss) pairs, with ``t``'s (``trainer``) PPO settings."""
    from falcon.losses.socialnav_ppo import SocialNavLoss

    return SocialNavLoss(net.trunk, net.actor_head_probabilistic, net.critic_head, aux=aux, beta_main=t.beta_main,
                         beta_aux=beta_aux, clip_epsilon=t.clip_epsilon, critic_coeff=t.critic_coeff,
                         entropy_coeff=t.entropy_coeff, normalize_advantage=t.normalize_advantage,
                         value_loss=t.value_loss)


def build_training(cfg: TrainConfig, env_factory: EnvFactory | None = None) -> TrainingParts:
    """Builds env, networks, aux heads, loss and optimizer (the config is assumed validated)."""
    from falcon.modules.actor_critic import build_policy
    from falcon.modules.recurrent_core import set_segment_lstm
    from falcon.modules.sequence_head import set_head_speed_paths
    from falcon.modules.visual_encoder import set_encoder_chunking, set_encoder_precision, set_encoder_speed_paths

    device = torch.device(cfg.trainer.device)
    env = build_env(cfg.env, cfg.reward, cfg.seed, env_factory)
    net = build_policy(env.observation_spec, env.action_spec, cfg.model.variant, **dict(cfg.model.overrides)).to(device)
    set_encoder_precision(net.network, cfg.model.precision)
    set_encoder_speed_paths(net.network, small_map_convs=cfg.model.small_map_convs,
                            channels_last_pool=cfg.model.channels_last_pool,
                            channels_last_cnn=cfg.model.channels_last_cnn)
    set_encoder_chunking(net.network, cfg.model.encoder_chunk_mib)  # (after the precision: bf16 halves the bytes)
    set_segment_lstm(net.network, cfg.model.segment_lstm)
    env = with_policy_transforms(env, net)
    log.info("policy %s: %.2f M parameters", net.variant.name, sum(p.numel() for p in net.parameters()) / 1e6)
    aux_heads, aux = build_aux(cfg, env, net.variant.hidden_size)
    aux_heads.to(device)
    set_head_speed_paths(aux_heads, packed_episodes=cfg.aux.packed_episodes, group_by_length=cfg.aux.group_by_length,
                         fused_attention=cfg.aux.fused_attention)
    t = cfg.trainer
    loss = build_loss(net, aux, t, cfg.aux.beta_aux)
    collect_policy = TensorDictSequential(net.trunk, net.critic_head, net.actor_head_probabilistic)
    parts = TrainingParts(env=env, net=net, collect_policy=collect_policy, aux_heads=aux_heads, loss=loss,
                          optimizer=None)  # type: ignore[arg-type]
    params = parts.parameters()
    # the fused kernel: one pass over all parameters (CPU and CUDA), the same update rule and state dict;
    # on/off in BENCHMARKS.md "Speed paths" (trainer.fused_adam)
    fused = t.fused_adam and all(p.device.type in ("cpu", "cuda") and p.dtype == torch.float32 for p in params)
    parts.optimizer = torch.optim.Adam(params, lr=t.lr, eps=t.adam_eps, fused=fused)
    return parts


def config_summary(cfg: TrainConfig) -> dict:
    """The config as plain dicts (for checkpoints and hparams)."""
    return dataclasses.asdict(cfg)
