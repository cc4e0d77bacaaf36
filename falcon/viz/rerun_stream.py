"""Headless rerun debug stream: every step of chosen sub-environments, written to a ``.rrd`` file.

Per episode (entity prefix ``episode_<n>``) on the ``step`` timeline:

- ``world/scene``: the scene mesh (static), ``world/goal`` (static);
- ``world/robot`` and ``world/robot_path``: pose and path so far;
- ``world/humans``, ``world/human_futures``: positions and true time-indexed futures;
- ``world/predicted_futures``: the trajectory head's prediction, when the
  tensordict carries ``keys.AUX_HUMAN_FUTURE``;
- ``depth``: the depth frame (metres), ``world/lidar``: the lidar's returns as points (the sensors
  ``env.sensors`` names); ``map/occupancy`` + ``map/robot``: the top-down grid;
- ``action/v``, ``action/omega``: the velocity command (``env.action=velocity``);
- ``reward/<term>`` and ``reward/total``: every reward term as a time series.

Open it with ``rerun FILE.rrd``. With ``episodes_per_file`` the stream is
cut into files ``STEM.KKKK.rrd`` (chunk ``KKKK`` holds episodes ``KKKK·n`` to
``KKKK·n + n − 1``), each closed, with its footer, as soon as its last episode
ends: a process killed later leaves them readable (only the chunks still open
lack their footer). All chunks share one recording id, so
``rerun STEM.*.rrd`` shows them as one recording.

>>> rec = RerunRecorder("debug.rrd", env, env_indices=[0])   # doctest: +SKIP
>>> rec.log_rollout(env.rollout(50))                         # doctest: +SKIP
>>> rec.close()                                              # doctest: +SKIP
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import rerun as rr
from tensordict import TensorDictBase

from falcon import keys

ROBOT_COLOR = (40, 120, 255)
HUMAN_COLOR = (255, 90, 40)
FUTURE_COLOR = (255, 200, 0)
PREDICTED_COLOR = (170, 0, 255)
GOAL_COLOR = (0, 200, 80)
LIDAR_COLOR = (0, 220, 220)


class RerunRecorder:
    """Writes the steps of ``env_indices`` sub-environments of a SocialNav env to ``path``.

    ``env`` is the (possibly transformed) env whose base is a
    :class:`~falcon.envs.socialnav_env.SocialNavEnv`: its scenes and grids give the
    static layers. ``max_episodes`` caps the episodes written (the file grows by
    about 70 kB per step at 128²). ``episodes_per_file`` (None: one file,
    ``path``) cuts the stream into chunk files (see the module docstring), the
    first episode numbered ``first_episode`` (a multiple of it, so that a resumed
    run starts a new chunk: :func:`next_free_episode`).
    """

    def __init__(self, path: str | os.PathLike, env, env_indices=(0,), max_episodes: int | None = 20,
                 application_id: str = "falcon", episodes_per_file: int | None = None, first_episode: int = 0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        base = getattr(env, "base_env", env)
        self.sim = base.sim
        self.env_indices = [int(i) for i in env_indices]
        self.max_episodes = max_episodes
        self.application_id = application_id
        self.episodes_per_file = episodes_per_file
        self.first_episode = first_episode
        self._episode = {i: None for i in self.env_indices}  # current episode number per env
        self._step = {i: 0 for i in self.env_indices}
        self._path = {i: [] for i in self.env_indices}
        self._episodes_written = 0
        self._meshes_logged: set[int] = set()
        self._streams: dict[int, rr.RecordingStream] = {}  # open files by chunk number
        self._started: dict[int, int] = {}  # episodes started / ended per chunk
        self._ended: dict[int, int] = {}
        if episodes_per_file is None:
            self._open(0)

    # --- public ------------------------------------------------------------------------
    def log_rollout(self, rollout: TensorDictBase) -> None:
        """Log a (B, T) rollout or collector batch, step by step, for the chosen sub-environments."""
        if rollout.batch_dims == 1:
            rollout = rollout.unsqueeze(-1)
        rollout = rollout.cpu()
        for t in range(rollout.shape[-1]):
            self.log_step(rollout[:, t])

    def log_step(self, td: TensorDictBase) -> None:
        """Log one step of a (B,) tensordict: the state at the root, the reward and ``done`` under ``"next"``."""
        nxt = td.get("next")
        is_init = td.get(keys.IS_INIT) if keys.IS_INIT in td.keys() else None
        for i in self.env_indices:
            if self._episode[i] is None or (is_init is not None and bool(is_init[i].item())):
                self._end_episode(i)  # (a segment restart cuts the episode in progress)
                self._start_episode(i, td)
            if self._episode[i] == -1:
                continue
            self._log_env_step(i, td, nxt)
            if bool(nxt.get("done")[i].item()):
                self._end_episode(i)

    def close(self) -> None:
        """Flush and close every file still open."""
        for chunk in list(self._streams):
            self._close(chunk)

    @property
    def files(self) -> list[Path]:
        """The files written so far, in chunk order."""
        return [self._file(chunk) for chunk in sorted(self._started)] if self.episodes_per_file else [self.path]

    # --- internals ---------------------------------------------------------------------
    def _file(self, chunk: int) -> Path:
        if self.episodes_per_file is None:
            return self.path
        return self.path.with_name(f"{self.path.stem}.{chunk:04d}{self.path.suffix}")

    def _open(self, chunk: int) -> rr.RecordingStream:
        rec = rr.RecordingStream(self.application_id, recording_id=self.path.stem)  # one recording over all chunks
        rec.save(str(self._file(chunk)))
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._streams[chunk] = rec
        return rec

    def _close(self, chunk: int) -> None:
        rec = self._streams.pop(chunk)
        rec.flush()
        rec.disconnect()  # writes the file's footer

    def _chunk(self, episode: int) -> int:
        return 0 if self.episodes_per_file is None else episode // self.episodes_per_file

    def _capped(self) -> bool:
        return self.max_episodes is not None and self._episodes_written >= self.max_episodes

    def _end_episode(self, i: int) -> None:
        episode, self._episode[i] = self._episode[i], None
        if episode is None or episode == -1 or self.episodes_per_file is None:
            return
        chunk = self._chunk(episode)
        self._ended[chunk] += 1
        full = self._started[chunk] == self.episodes_per_file or self._capped()
        if full and self._ended[chunk] == self._started[chunk] and chunk in self._streams:
            self._close(chunk)

    def _start_episode(self, i: int, td: TensorDictBase) -> None:
        if self._capped():
            self._episode[i] = -1
            return
        self._episode[i] = self.first_episode + self._episodes_written
        self._episodes_written += 1
        chunk = self._chunk(self._episode[i])
        if chunk not in self._streams and self.episodes_per_file is not None:
            self._open(chunk)
        self._started[chunk] = self._started.get(chunk, 0) + 1
        self._ended.setdefault(chunk, 0)
        self._step[i] = 0
        self._path[i] = []
        rec, prefix = self._streams[chunk], self._prefix(i)
        scene_k = int(td.get(keys.SCENE_INDEX)[i].item())
        scene = self.sim.world.scenes[scene_k]
        grid = self.sim.world.navgrids[scene_k]
        mesh = scene.mesh
        rec.log(f"{prefix}/world/scene", rr.Mesh3D(vertex_positions=np.asarray(mesh.vertices, np.float32),
                                                   triangle_indices=np.asarray(mesh.faces, np.uint32)), static=True)
        goal = td.get(keys.GOAL_WORLD)[i].numpy()
        rec.log(f"{prefix}/world/goal", rr.Points3D([[goal[0], goal[1], grid.floor_z + 0.05]], radii=0.2,
                                                    colors=[GOAL_COLOR]), static=True)
        occupancy = np.where(grid.navigable, 255, np.where(grid.free, 160, 40)).astype(np.uint8)[::-1]
        rec.log(f"{prefix}/map/occupancy", rr.Image(occupancy), static=True)
        episode = self.sim.world.episodes[int(td.get(keys.EPISODE_INDEX)[i].item())]
        rec.log(f"{prefix}/episode_id", rr.TextDocument(str(episode.episode_id)), static=True)

    def _prefix(self, i: int) -> str:
        return f"episode_{self._episode[i]:04d}"

    def _log_env_step(self, i: int, state: TensorDictBase, nxt: TensorDictBase) -> None:
        rec, prefix = self._streams[self._chunk(self._episode[i])], self._prefix(i)
        rec.set_time("step", sequence=self._step[i])
        self._step[i] += 1
        pose = state.get(keys.ROBOT_POSE)[i].numpy().astype(np.float64)
        grid = self.sim.world.navgrids[int(state.get(keys.SCENE_INDEX)[i].item())]
        z = grid.floor_z
        self._path[i].append([pose[0], pose[1], z + 0.05])
        heading = [np.cos(pose[2]) * 0.4, np.sin(pose[2]) * 0.4, 0.0]
        rec.log(f"{prefix}/world/robot", rr.Points3D([[pose[0], pose[1], z + 0.6]], radii=0.25, colors=[ROBOT_COLOR]))
        rec.log(f"{prefix}/world/robot_heading", rr.Arrows3D(origins=[[pose[0], pose[1], z + 1.25]], vectors=[heading],
                                                             colors=[ROBOT_COLOR]))
        rec.log(f"{prefix}/world/robot_path", rr.LineStrips3D([self._path[i]], colors=[ROBOT_COLOR], radii=0.03))
        mask = state.get(keys.HUMAN_MASK)[i].numpy()
        humans = state.get(keys.HUMAN_POS_WORLD)[i].numpy()[mask]
        rec.log(f"{prefix}/world/humans", rr.Points3D(np.c_[humans, np.full(len(humans), z + 0.85)], radii=0.3,
                                                      colors=[HUMAN_COLOR]))
        futures = self._to_world(state.get(keys.HUMAN_FUTURE)[i].numpy()[mask], pose)
        rec.log(f"{prefix}/world/human_futures", rr.LineStrips3D(
            [np.c_[np.vstack([h[None], f]), np.full(len(f) + 1, z + 0.1)] for h, f in zip(humans, futures)],
            colors=[FUTURE_COLOR], radii=0.03))
        if keys.AUX_HUMAN_FUTURE in state.keys(True, True):
            predicted = self._to_world(state.get(keys.AUX_HUMAN_FUTURE)[i].detach().numpy()[mask], pose)
            rec.log(f"{prefix}/world/predicted_futures", rr.LineStrips3D(
                [np.c_[f, np.full(len(f), z + 0.15)] for f in predicted], colors=[PREDICTED_COLOR], radii=0.03))
        if keys.DEPTH in state.keys():  # (env.sensors without depth: lidar only)
            depth = state.get(keys.DEPTH)[i, 0].numpy() * self.sim.renderer.max_depth
            rec.log(f"{prefix}/depth", rr.DepthImage((depth * 1000).astype(np.uint16), meter=1000.0))
        if keys.LIDAR in state.keys():
            rec.log(f"{prefix}/world/lidar", rr.Points3D(self._lidar_points(state.get(keys.LIDAR)[i, 0].numpy(), pose, z),
                                                         radii=0.03, colors=[LIDAR_COLOR]))
        action = state.get(keys.ACTION)[i] if keys.ACTION in state.keys() else None
        if action is not None and action.numel() == 2:  # env.action=velocity: the [v, ω] command of this step
            rec.log(f"{prefix}/action/v", rr.Scalars(float(action[0])))
            rec.log(f"{prefix}/action/omega", rr.Scalars(float(action[1])))
        cell = grid.world_to_cell(pose[:2])
        rec.log(f"{prefix}/map/robot", rr.Points2D([[cell[1], grid.shape[0] - 1 - cell[0]]], radii=3.0,
                                                   colors=[ROBOT_COLOR]))
        rec.log(f"{prefix}/reward/total", rr.Scalars(float(nxt.get(keys.REWARD)[i].item())))
        if keys.REWARD_TERMS in nxt.keys():
            for name, value in nxt.get(keys.REWARD_TERMS).items():
                rec.log(f"{prefix}/reward/{name}", rr.Scalars(float(value[i].item())))

    def _lidar_points(self, scan: np.ndarray, pose: np.ndarray, floor_z: float) -> np.ndarray:
        """(K, 3) world points of a lidar scan's returns (beam k at 2πk/N CCW from the heading; misses left out)."""
        lidar = self.sim.lidar
        hit = scan < 1.0
        angles = pose[2] + 2.0 * np.pi * np.arange(len(scan)) / len(scan)
        r = scan * lidar.max_range
        return np.c_[pose[0] + r * np.cos(angles), pose[1] + r * np.sin(angles),
                     np.full(len(scan), floor_z + lidar.height)][hit]

    @staticmethod
    def _to_world(points_robot: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """(..., 2) robot-frame points into the world frame of ``pose``."""
        c, s = np.cos(pose[2]), np.sin(pose[2])
        x, y = points_robot[..., 0], points_robot[..., 1]
        return np.stack([pose[0] + c * x - s * y, pose[1] + s * x + c * y], axis=-1)


def next_free_episode(path: str | os.PathLike, episodes_per_file: int) -> int:
    """The first episode number of the chunk after every ``STEM.KKKK.rrd`` beside ``path`` (0 when there is none)."""
    path = Path(path)
    pattern = re.compile(rf"^{re.escape(path.stem)}\.(\d{{4,}}){re.escape(path.suffix)}$")
    chunks = [int(m.group(1)) for p in path.parent.glob(f"{path.stem}.*{path.suffix}") if (m := pattern.match(p.name))]
    return (max(chunks) + 1) * episodes_per_file if chunks else 0
