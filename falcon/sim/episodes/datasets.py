"""Built-in episode datasets, generated on demand from seeds and cached (SPEC §10).

==================  ===============  ==============================================
name                splits           scenes (role)
==================  ===============  ==============================================
social-proc-home    train/val/test   procedural ``home`` and ``office`` scenes, alternating
                                     (the role of Social-HM3D)
social-proc-hall    test             procedural ``hall`` scenes plus the Skokloster castle
                                     map (the role of Social-MP3D: zero-shot tests)
==================  ===============  ==============================================

Default sizes: train 8 scenes x 50 episodes (small, for CPU training); val
8 x 25 = 200 and test 20 x 25 = 500, so that a success rate's 95 % interval is
about +-7 and +-4.4 points; hall test 11 hall scenes + the castle, 25 episodes
each = 300 (+-5.6 points). ``num_scenes`` / ``episodes_per_scene`` override
them. Each split uses its own scene seeds (disjoint across splits), derived
from ``seed``; the first scenes of a larger split are those of a smaller one.
A first use builds a default split in about 15 s on one core.

The zero-shot hall set is calibrated to be at least as hard for A* (blind to
humans) as the home test set, as in the paper (A* 43.85 % on Social-MP3D vs
46.14 % on Social-HM3D). Open halls with 4-6 humans spread over 200-400 m²
were much easier (A* 70 % vs 44 % at home), so hall scenes are generator
version 2 (two or three halls joined by ordinary doors, filled with rows of
stands along aisles where a robot and a human barely pass each other, see
:mod:`falcon.sim.scenes.aisles`) and the hall split samples episodes over
twice the home geodesic range, 6-24 m (``SplitSpec.sampler``; a caller's
``sampler`` option still wins). The number of humans per navigable area is
SPEC §3's rule for both datasets; the castle scene is unchanged. The measured
A* rates are in docs/datasets.md.

The cache lives in ``root``, else ``$FALCON_DATA_DIR``, else
``~/.cache/falcon-socialnav``::

    ROOT/NAME/scenes/<family>/<family>_<seed>.glb   (+ .json, .stage_config.json)
    ROOT/NAME/<split>/<split>.json.gz               the episodes, scene_id relative to scenes/
    ROOT/NAME/<split>/manifest.json                 generator versions, seeds, sizes

A split is rebuilt when its manifest does not match what is asked (other
seed, sizes, sampler settings or generator version); else it is reused.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from falcon.assets import SCENES
from falcon.atomic import write_bytes
from falcon.sim.scenes import procedural
from falcon.sim.episodes.episode_sampler import EpisodeSamplerConfig, sample_episodes
from falcon.sim.episodes.episodes import Episode, load_episodes, save_episodes
from falcon.sim.episodes.scene_ids import scene_path
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.crowd.population import PopulationBins
from falcon.sim.scenes.loading import load_scene
from falcon.sim.scenes.topdown import scene_from_topdown
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

DATASETS_VERSION = 1  # bump when the episodes a manifest describes would change
DATA_DIR_ENV = "FALCON_DATA_DIR"
DEFAULT_ROOT = Path("~/.cache/falcon-socialnav")
CASTLE_MAP_NAME = "skokloster-castle_topdown_islands.npy"
DEFAULT_CASTLE_MAP = SCENES / CASTLE_MAP_NAME  # shipped in the package (falcon/assets/scenes, Habitat-sim's MIT test assets)
CASTLE_SCENE_ID = "castle/skokloster-castle.glb"
CASTLE_MAP_CELL = 0.1  # m, cell of Habitat's top-down map
_SPLIT_SEED_STRIDE = 10_000  # scene seeds of split k start at k * stride (+ seed * 100 * stride)


@dataclass(frozen=True)
class SplitSpec:
    """Default content of one split of a built-in dataset."""

    families: tuple[str, ...]  # procedural families, used in turn
    num_scenes: int  # procedural scenes
    episodes_per_scene: int
    castle: bool = False  # add the castle map as one more scene
    sampler: dict = field(default_factory=dict)  # EpisodeSamplerConfig fields this split changes (a caller's sampler option wins)


BUILTIN: dict[str, dict[str, SplitSpec]] = {
    "social-proc-home": {
        "train": SplitSpec(("home", "office"), 8, 50),
        "val": SplitSpec(("home", "office"), 8, 25),  # 200 episodes
        "test": SplitSpec(("home", "office"), 20, 25),  # 500 episodes
    },
    "social-proc-hall": {
        # 300 episodes. Aisled halls (generator 2) and twice the home geodesic range, so that A* does no
        # better here than at home (the paper's Social-MP3D vs Social-HM3D); the humans per area stay SPEC §3's.
        "test": SplitSpec(("hall",), 11, 25, castle=True, sampler={"min_geodesic": 6.0, "max_geodesic": 24.0}),
    },
}
_SPLIT_ORDER = ("train", "val", "test")


@dataclass
class DatasetOptions:
    """What a caller (``env.extra`` in the config) may change about a built-in dataset."""

    seed: int = 0  # base seed of scenes and episodes
    num_scenes: int | None = None  # procedural scenes in the split (None: the split's default)
    episodes_per_scene: int | None = None  # episodes per scene (None: the split's default)
    castle_map: str | None = None  # path of skokloster-castle_topdown_islands.npy (None: the packaged copy)
    include_castle: bool = True  # social-proc-hall: add the castle map scene
    navgrid_cell: float = 0.05  # m, grid the episodes are sampled and checked on (the env's)
    robot_radius: float = 0.25  # m, erosion of that grid
    sampler: dict = field(default_factory=dict)  # EpisodeSamplerConfig fields, e.g. {"min_geodesic": 2.0}

    def __post_init__(self) -> None:
        def bad(key, value, accepted):
            return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path="dataset options", field=key)

        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise bad("seed", self.seed, "an integer >= 0")
        for key in ("num_scenes", "episodes_per_scene"):
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise bad(key, v, "an integer >= 0 or null")
        for key in ("navgrid_cell", "robot_radius"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise bad(key, v, "a positive number (m)")
        names = {f.name for f in dataclasses.fields(EpisodeSamplerConfig)}
        unknown = sorted(set(self.sampler) - names)
        if unknown:
            raise bad(f"sampler.{unknown[0]}", self.sampler[unknown[0]], "one of " + ", ".join(sorted(names)))

    def sampler_config(self, defaults: dict | None = None) -> EpisodeSamplerConfig:
        """The sampler settings: EpisodeSamplerConfig's, then the split's ``defaults``, then ``sampler``."""
        kw = {**(defaults or {}), **self.sampler}
        if isinstance(kw.get("population"), dict):
            kw["population"] = PopulationBins(**kw["population"])
        return EpisodeSamplerConfig(**kw)


def data_root(root=None) -> Path:
    """The cache folder: ``root``, else ``$FALCON_DATA_DIR``, else ``~/.cache/falcon-socialnav``."""
    return Path(root or os.environ.get(DATA_DIR_ENV) or DEFAULT_ROOT).expanduser()


def scenes_dir(name: str, root=None) -> Path:
    """The folder a built-in dataset's ``scene_id`` paths are relative to."""
    return data_root(root) / name / "scenes"


def load_dataset(name: str, split: str, root=None, *, scenes: dict | None = None, navgrids: dict | None = None,
                 **options) -> tuple[list[Path], list[Episode]]:
    """Scene files and episodes of a built-in dataset split, building the cache when needed.

    ``options``: the fields of :class:`DatasetOptions`. Returns the scene paths
    (each episode's ``scene_id`` is its path relative to :func:`scenes_dir`)
    and the validated episodes. ``scenes`` / ``navgrids``: optional dicts the
    loader fills with the Scene and NavGrid of each scene_id (see
    :func:`~falcon.sim.episodes.episodes.load_episodes`), so callers need not build them again.
    """
    if name not in BUILTIN:
        raise FalconInputError(f"unknown dataset {name!r}; known: {', '.join(BUILTIN)}", field="dataset")
    if split not in BUILTIN[name]:
        raise FalconInputError(f"{name} has no {split!r} split; it has: {', '.join(BUILTIN[name])}", field="split")
    known = {f.name for f in dataclasses.fields(DatasetOptions)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise FalconInputError(f"unknown dataset option {unknown[0]!r}; accepted: {', '.join(sorted(known))}",
                               path="dataset options", field=unknown[0])
    opts = DatasetOptions(**options)
    base = data_root(root) / name
    plan = _split_plan(name, split, opts)
    scene_root, split_dir = base / "scenes", base / _split_folder(split, plan, opts)
    if not plan["scenes"] or plan["episodes_per_scene"] == 0:
        raise FalconInputError(f"{name}/{split} would be empty ({len(plan['scenes'])} scenes x "
                               f"{plan['episodes_per_scene']} episodes); ask for at least one of each",
                               path="dataset options", field="num_scenes")
    manifest_path = split_dir / "manifest.json"
    episodes_path = split_dir / f"{split}.json.gz"
    scene_paths = [scene_path(scene_root, s["scene_id"], source=manifest_path) for s in plan["scenes"]]
    if not (_read_json(manifest_path) == plan and episodes_path.is_file() and all(p.is_file() for p in scene_paths)):
        _build(name, split, plan, opts, scene_root, episodes_path)
        write_bytes(manifest_path, (json.dumps(plan, indent=2, sort_keys=True) + "\n").encode())
    else:
        log.info("%s/%s: reusing %s", name, split, split_dir)
    episodes = load_episodes(episodes_path, scene_root, scenes=scenes, navgrids=navgrids,
                             navgrid_cell=opts.navgrid_cell, robot_radius=opts.robot_radius)
    return scene_paths, episodes


def split_dir(name: str, split: str, root=None, **options) -> Path:
    """The cache folder of a built-in split asked for with ``options`` (where its files live)."""
    opts = DatasetOptions(**options)
    return data_root(root) / name / _split_folder(split, _split_plan(name, split, opts), opts)


def _split_folder(split: str, plan: dict, opts: DatasetOptions) -> str:
    """``<split>`` for the default options, ``<split>-<hash of the plan>`` for any other.

    A variant (other sizes, seed or sampler) gets its own folder, so asking for one
    never replaces the cache another run relies on.
    """
    default = _split_plan(plan["dataset"], split, DatasetOptions(castle_map=opts.castle_map))
    if plan == default:
        return split
    return f"{split}-{zlib.crc32(json.dumps(plan, sort_keys=True).encode()):08x}"


def _split_plan(name: str, split: str, opts: DatasetOptions) -> dict:
    """Everything that determines the split's files (this is its manifest)."""
    spec = BUILTIN[name][split]
    n_scenes = spec.num_scenes if opts.num_scenes is None else opts.num_scenes
    per_scene = spec.episodes_per_scene if opts.episodes_per_scene is None else opts.episodes_per_scene
    first = (opts.seed * 100 + _SPLIT_ORDER.index(split)) * _SPLIT_SEED_STRIDE
    scenes = []
    for k in range(n_scenes):
        family = spec.families[k % len(spec.families)]
        seed = first + k
        scenes.append({"scene_id": f"{family}/{family}_{seed:05d}.glb", "family": family, "seed": seed})
    if spec.castle and opts.include_castle:
        castle = _castle_map(opts)
        scenes.append({"scene_id": CASTLE_SCENE_ID, "family": "castle", "map_crc32": zlib.crc32(castle.read_bytes())})
    plan = {
        "dataset": name,
        "split": split,
        "versions": {"datasets": DATASETS_VERSION, "procedural": _generator_version(spec.families)},
        "seed": opts.seed,
        "scenes": scenes,
        "episodes_per_scene": per_scene,
        "navgrid_cell": opts.navgrid_cell,
        "robot_radius": opts.robot_radius,
        "sampler": dataclasses.asdict(opts.sampler_config(spec.sampler)),
    }
    return json.loads(json.dumps(plan))  # as it reads back from the manifest (tuples become lists)


def _generator_version(families: tuple[str, ...]) -> int | dict:
    """The split's scene generator version: one int when its families share it, else one per family.

    An int keeps the manifests of splits whose families never changed (home and office, at 1) as they were.
    """
    versions = {f: procedural.GENERATOR_VERSIONS[f] for f in families}
    return next(iter(versions.values())) if len(set(versions.values())) == 1 else versions


def _castle_map(opts: DatasetOptions) -> Path:
    path = Path(opts.castle_map).expanduser() if opts.castle_map else DEFAULT_CASTLE_MAP
    if not path.is_file():
        raise FalconInputError(
            f"the castle map {CASTLE_MAP_NAME} (Habitat-sim test assets) is not at {path}; set the dataset option "
            "castle_map (env.extra.castle_map) to its path, or include_castle: false to leave the castle out",
            path=path, field="castle_map")
    return path


def _build(name: str, split: str, plan: dict, opts: DatasetOptions, scene_root: Path, episodes_path: Path) -> None:
    """Generate the split's scenes and episodes into the cache."""
    sampler = opts.sampler_config(BUILTIN[name][split].sampler)
    scenes, episodes = {}, []
    log.info("%s/%s: building %d scenes x %d episodes in %s", name, split, len(plan["scenes"]),
             plan["episodes_per_scene"], scene_root.parent)
    for k, entry in enumerate(tqdm(plan["scenes"], desc=f"{name}/{split}", unit="scene")):
        sid = entry["scene_id"]
        if entry["family"] == "castle":
            grid = np.load(_castle_map(opts), allow_pickle=False)
            scene = scene_from_topdown(grid, cell=CASTLE_MAP_CELL, name=Path(sid).stem)
        else:
            scene = procedural.generate_scene(entry["family"], entry["seed"])
        glb = procedural.export_scene(scene, scene_path(scene_root, sid, source=episodes_path).parent)
        # Sample on the grid of the file as the env will load it, not of the in-memory mesh.
        scenes[sid] = load_scene(glb)
        navgrid = build_navgrid(scenes[sid], cell=opts.navgrid_cell, robot_radius=opts.robot_radius)
        rng = np.random.default_rng([opts.seed, zlib.crc32(f"{name}/{split}/{sid}".encode())])
        per_scene = plan["episodes_per_scene"]
        episodes += sample_episodes(navgrid, sid, per_scene, rng, sampler, id_start=k * per_scene)
    save_episodes(episodes_path, episodes, scenes)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
