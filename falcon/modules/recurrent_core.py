"""The shared trunk: observation encoders + a stacked LSTM, writing the latent δ_R.

SPEC §5 (habitat-baselines' ``PointNavResNetNet``)::

    depth        -> depth encoder (visual_encoder.py)      -> hidden   (when the env has depth)
    lidar        -> lidar encoder (lidar_encoder.py)       -> hidden   (when the env has lidar)
    pointgoal    -> Linear(3 -> 32)                          -> 32
    prev_action  -> Embedding(5, 32)                         -> 32   (env.action=discrete)
                 or Linear(2 -> 32) of the previous (v, ω)   -> 32   (env.action=velocity)
    concat -> 2-layer torchrl LSTMModule(hidden) -> keys.LATENT (δ_R)

The sensors are those of the env's observation spec (``env.sensors``; ``sensors``
lists them in the order of :data:`falcon.keys.SENSOR_KEYS`). The trunk reads
only them, ``pointgoal``, ``prev_action`` (:data:`falcon.keys.POLICY_INPUT_KEYS`),
``is_init`` and its recurrent state, so privileged keys cannot reach the policy. It runs one step
on ``(B,)`` tensordicts (collection; the hidden state is zeroed where
``is_init``) and whole ``(B, T)`` sequences inside
``torchrl.modules.set_recurrent_mode(True)`` (losses), where each sequence
starts from the hidden state stored at its first step and restarts from the
stored (primer-zeroed) state at every ``is_init`` inside it. There the LSTM
runs, by default, as one fused call per group of segments
(:func:`~falcon.modules.segment_lstm.lstm_over_segments`, the
``model.segment_lstm`` speed path, :func:`set_segment_lstm`) rather than
torchrl's packed sequence; it computes the same latent, and writes only it.

The LSTM's recurrent state lives under :data:`RECURRENT_STATE_H` /
:data:`RECURRENT_STATE_C` (``(B, layers, hidden)``), written to
``("next", ...)``; :meth:`RecurrentTrunk.make_primer` makes the
``TensorDictPrimer`` the env needs so collectors carry it from step to step
and reset it at episode starts.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.modules import LSTMModule

from falcon import keys
from falcon.errors import FalconInputError
from falcon.modules.lidar_encoder import LidarEncoder
from falcon.modules.segment_lstm import lstm_over_segments
from falcon.modules.visual_encoder import make_depth_encoder
from falcon.modules.variants import PolicyVariant

__all__ = ["ObservationEncoder", "RecurrentTrunk", "RECURRENT_STATE_H", "RECURRENT_STATE_C", "TRUNK_FEATURES",
           "set_segment_lstm"]

RECURRENT_STATE_H = "recurrent_state_h"  # (B, lstm_layers, hidden) LSTM h, input to this step
RECURRENT_STATE_C = "recurrent_state_c"  # (B, lstm_layers, hidden) LSTM c, input to this step
#: the concatenated encoder features fed to the LSTM; internal, not kept in the output
TRUNK_FEATURES = ("_trunk", "features")


class ObservationEncoder(nn.Module):
    """Encodes (the sensors, pointgoal, prev_action) into one feature vector per step.

    Args:
        variant: the network sizes.
        depth_shape: ``(C, h, w)`` of the depth observation, or None for an env without depth.
        goal_dim: width of the point goal (3: ``[d, cos θ, sin θ]``).
        num_prev_actions: values ``prev_action`` takes (5: 0 = episode start, else action + 1); unused
            under velocity control.
        lidar_shape: ``(C, N)`` of the lidar observation, or None (the default) for an env without lidar.
        prev_action_dim: width of a continuous ``prev_action`` (the previous velocity command, zeros at an
            episode start), or None (the default) for discrete actions.

    ``forward`` takes the sensors' tensors in the order of :attr:`sensors`, then pointgoal and prev_action.
    """

    def __init__(self, variant: PolicyVariant, depth_shape: tuple[int, ...] | None, goal_dim: int,
                 num_prev_actions: int | None, lidar_shape: tuple[int, ...] | None = None,
                 prev_action_dim: int | None = None):
        super().__init__()
        if depth_shape is None and lidar_shape is None:
            raise FalconInputError(f"no sensor: the policy needs one of {list(keys.SENSOR_KEYS)} (env.sensors)",
                                   field="observation_spec")
        # (a depth-only encoder registers exactly the modules it did before the lidar: old checkpoints load)
        self.depth_encoder = make_depth_encoder(variant, depth_shape) if depth_shape is not None else None
        if lidar_shape is not None:
            if len(lidar_shape) != 2:
                raise FalconInputError(f"lidar spec shape must be (C, N), got {tuple(lidar_shape)}",
                                       field="observation_spec.lidar")
            self.lidar_encoder = LidarEncoder(int(lidar_shape[0]), int(lidar_shape[1]), variant.hidden_size)
        else:
            self.lidar_encoder = None
        self.goal_encoder = nn.Linear(goal_dim, variant.goal_embed)
        # (a discrete encoder registers only action_embedding, as before: old checkpoints load)
        if prev_action_dim is None:
            self.action_embedding = nn.Embedding(num_prev_actions, variant.action_embed)
            self.action_encoder = None
        else:
            self.action_embedding = None
            self.action_encoder = nn.Linear(prev_action_dim, variant.action_embed)
        encoders = {keys.DEPTH: self.depth_encoder, keys.LIDAR: self.lidar_encoder}
        #: the sensor keys this encoder reads, in the order of keys.SENSOR_KEYS
        self.sensors = tuple(k for k in keys.SENSOR_KEYS if encoders[k] is not None)
        self._sensor_encoders = [encoders[k] for k in self.sensors]  # (a plain list: the modules are registered above)
        self.out_features = (sum(e.out_features for e in self._sensor_encoders) + variant.goal_embed
                             + variant.action_embed)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        *sensors, pointgoal, prev_action = inputs
        if len(sensors) != len(self.sensors):
            raise TypeError(f"expected the tensors of {list(self.sensors)}, pointgoal and prev_action; "
                            f"got {len(inputs)} tensors")
        if self.action_encoder is not None:
            action = self.action_encoder(prev_action.to(pointgoal.dtype))
        else:
            if prev_action.dim() == pointgoal.dim():  # tolerate a trailing singleton (B, 1)
                prev_action = prev_action.squeeze(-1)
            action = self.action_embedding(prev_action.long())
        return torch.cat(
            [*(enc(x) for enc, x in zip(self._sensor_encoders, sensors)), self.goal_encoder(pointgoal), action],
            dim=-1,
        )


class RecurrentTrunk(TensorDictModuleBase):
    """Encoders + LSTM core as one tensordict module writing :data:`falcon.keys.LATENT`.

    In keys: the sensors (depth and / or lidar), pointgoal, prev_action, is_init, the two recurrent states.
    Out keys: ``LATENT`` and ``("next", RECURRENT_STATE_H/C)``.
    """

    def __init__(self, variant: PolicyVariant, depth_shape: tuple[int, ...] | None, goal_dim: int = 3,
                 num_prev_actions: int | None = 5, lidar_shape: tuple[int, ...] | None = None,
                 prev_action_dim: int | None = None):
        super().__init__()
        self.variant = variant
        encoder = ObservationEncoder(variant, depth_shape, goal_dim, num_prev_actions, lidar_shape, prev_action_dim)
        #: the sensor keys the policy reads (what a checkpoint records), in the order of keys.SENSOR_KEYS
        self.sensors = encoder.sensors
        observations = [*self.sensors, keys.POINTGOAL, keys.PREV_ACTION]
        # registered once (through the TensorDictModule), so the state_dict holds each weight once
        self.encoder_module = TensorDictModule(encoder, in_keys=observations, out_keys=[TRUNK_FEATURES])
        self.lstm = LSTMModule(
            input_size=encoder.out_features,
            hidden_size=variant.hidden_size,
            num_layers=variant.lstm_layers,
            in_keys=[TRUNK_FEATURES, RECURRENT_STATE_H, RECURRENT_STATE_C, keys.IS_INIT],
            out_keys=[keys.LATENT, ("next", RECURRENT_STATE_H), ("next", RECURRENT_STATE_C)],
        )
        # habitat-baselines' RNNStateEncoder init: orthogonal weights, zero biases
        for name, param in self.lstm.lstm.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(param)
            elif "bias" in name:
                nn.init.zeros_(param)
        self.hidden_size = variant.hidden_size
        #: recurrent mode through lstm_over_segments (model.segment_lstm); off, torchrl's LSTMModule
        self.segment_lstm = True
        self.in_keys = [*observations, keys.IS_INIT, RECURRENT_STATE_H, RECURRENT_STATE_C]
        self.out_keys = [keys.LATENT, ("next", RECURRENT_STATE_H), ("next", RECURRENT_STATE_C)]

    @property
    def encoder(self) -> ObservationEncoder:
        """The observation encoders (the sensors, point goal, previous action)."""
        return self.encoder_module.module

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        features = self.encoder_module.module(*(tensordict.get(k) for k in self.encoder_module.in_keys))
        if self.segment_lstm and self.lstm.recurrent_mode:
            return tensordict.set(keys.LATENT, self._sequence_latent(tensordict, features))
        # the LSTM module reshapes every entry it is given: hand it its own keys only, not the
        # whole env tensordict (depth and the privileged keys cost ~4 ms a step at B = 16 otherwise)
        sub = tensordict.select(*(k for k in self.lstm.in_keys if k != TRUNK_FEATURES), strict=False)
        sub.set(TRUNK_FEATURES, features)
        self.lstm(sub)
        return tensordict.update(sub.select(*self.lstm.out_keys))

    def _sequence_latent(self, tensordict: TensorDictBase, features: torch.Tensor) -> torch.Tensor:
        """The latent of ``(..., T)`` sequences, each episode segment from the state stored at its first step."""
        if tensordict.ndim == 0:
            raise ValueError("recurrent mode needs a tensordict with a time dim (its last batch dim)")
        shape = tensordict.shape
        steps = shape[-1]

        def rows(t: torch.Tensor) -> torch.Tensor:  # (..., T, *F) -> (rows, T, *F)
            return t.reshape(-1, steps, *t.shape[len(shape):])

        states = []
        for key in (RECURRENT_STATE_H, RECURRENT_STATE_C):
            state = tensordict.get(key, None)
            states.append(rows(state) if state is not None else features.new_zeros(
                rows(features).shape[:2] + (self.lstm.lstm.num_layers, self.hidden_size)))
        latent = lstm_over_segments(self.lstm.lstm, rows(features), rows(tensordict.get(keys.IS_INIT)), *states)
        return latent.reshape(*shape, self.hidden_size)

    def make_primer(self):
        """A fresh ``TensorDictPrimer`` for the recurrent state (one per env it is appended to)."""
        return self.lstm.make_tensordict_primer()


def set_segment_lstm(module: torch.nn.Module, on: bool) -> int:
    """Sets ``segment_lstm`` (``model.segment_lstm``) of every :class:`RecurrentTrunk` inside ``module``; returns how many."""
    trunks = [m for m in module.modules() if isinstance(m, RecurrentTrunk)]
    for m in trunks:
        m.segment_lstm = bool(on)
    return len(trunks)
