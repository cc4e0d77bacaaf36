"""The package stands alone: a built wheel, installed in a fresh venv, trains and evaluates from an empty folder.

The fresh venv borrows this interpreter's dependencies through a ``.pth`` file
holding a plain path line: that adds the site-packages folder to ``sys.path``
without running its ``.pth`` files, so the editable install's finder (which
maps ``falcon`` to the repository) stays off and only the wheel's copy of
``falcon`` can be imported. The wheel is built from a copy of the sources, so
the repository gets no ``build/`` or ``*.egg-info``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from omegaconf import OmegaConf

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "falcon", "conf")  # what the build reads
ASSETS = ("chair.glb", "simple_room.glb", "stage_floor1.glb", "skokloster-castle_topdown_islands.npy", "README.md")
# Quickstart cut to a few seconds of work: 2 sub-envs, 16² depth, 2 updates of 16 frames, 2 validation episodes.
TRAIN_TINY = ["env.num_envs=2", "env.resolution=16", "env.max_steps=20", "+env.extra.num_scenes=1",
              "+env.extra.episodes_per_scene=4", "trainer.rollout_length=8", "trainer.total_frames=32",
              "trainer.validation.episodes=2", "trainer.validation.num_envs=2", "logger.progress_bar=false"]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    before = {p.name for p in REPO.iterdir()}
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(REPO / name, src / name)
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                            "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    (path,) = (tmp / "dist").glob("falcon_socialnav-*.whl")
    junk = {n for n in {p.name for p in REPO.iterdir()} - before if n in ("build", "dist") or n.endswith(".egg-info")}
    assert not junk, f"building the wheel left {sorted(junk)} in the repository"
    return path


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv holding only the wheel, with this interpreter's site-packages as a plain path."""
    root = tmp_path_factory.mktemp("venv") / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True, timeout=120)
    python = root / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    outer = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    (site / "borrowed-dependencies.pth").write_text("".join(f"{p}\n" for p in outer))
    # --ignore-installed: pip must not touch the editable falcon-socialnav it sees on the borrowed path.
    install = subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed",
                              str(wheel)], capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]
    return root


@pytest.fixture()
def empty_cwd(tmp_path) -> Path:
    cwd = tmp_path / "work"
    cwd.mkdir()
    return cwd


def _env(tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["FALCON_DATA_DIR"] = str(tmp_path / "falcon-data")
    return env


def test_the_wheel_holds_every_module_config_and_asset(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = {p.relative_to(REPO).as_posix() for p in (REPO / "falcon").rglob("*.py")}
    assert modules - names == set(), "a package is missing from [tool.setuptools] packages in pyproject.toml"
    configs = {"falcon/" + p.relative_to(REPO).as_posix() for p in (REPO / "conf").rglob("*.yaml")}
    assert configs and configs - names == set()
    assert "falcon/conf/__init__.py" in names and "falcon/conf/experiment/quickstart.yaml" in names
    assert {f"falcon/assets/scenes/{a}" for a in ASSETS} <= names


def test_falcon_imports_from_the_venv_not_the_repository(venv, empty_cwd):
    probe = ("import json, sys, falcon, falcon.assets, falcon.pretrained as p, falcon.cli.train as t; "
             "print(json.dumps([falcon.__file__, str(t.CONF_DIR), str(falcon.assets.SCENES), "
             "[type(f).__name__ for f in sys.meta_path], str(p.FOLDER), p.names()]))")
    out = subprocess.run([str(venv / "bin" / "python"), "-c", probe], cwd=empty_cwd, capture_output=True, text=True,
                         env=_env(empty_cwd.parent), timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    package, conf, scenes, finders, starts, names = json.loads(out.stdout)
    site = venv.resolve()
    assert names and names == sorted(p.stem for p in (Path(__file__).parents[1] / "falcon" / "pretrained").glob("*.pt"))
    for path in (package, conf, scenes, starts):
        assert Path(path).resolve().is_relative_to(site), path
    assert "_EditableFinder" not in finders  # the repository's editable install is off
    assert Path(conf, "experiment", "quickstart.yaml").is_file()


def test_train_quickstart_from_an_empty_folder(venv, empty_cwd):
    run = subprocess.run([str(venv / "bin" / "falcon-train"), "experiment=quickstart", *TRAIN_TINY], cwd=empty_cwd,
                         capture_output=True, text=True, env=_env(empty_cwd.parent), timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert not (empty_cwd / "conf").exists()
    (run_dir,) = (empty_cwd / "outputs" / "quickstart").iterdir()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 32 and summary["name"] == "quickstart"
    assert (run_dir / "checkpoints" / "policy_final.pt").is_file()
    assert "| policy |" in run.stdout and "| A* |" in run.stdout  # the validation table: trained policy and A*
    sources = OmegaConf.load(run_dir / ".hydra" / "hydra.yaml").hydra.runtime.config_sources
    assert {"path": "falcon.conf", "schema": "pkg", "provider": "main"} in [dict(s) for s in sources]


def test_eval_astar_on_the_castle_from_an_empty_folder(venv, empty_cwd):
    # The hall test split with no procedural scene is the castle alone: its map must come from the wheel.
    args = ["policy=astar", "dataset=social-proc-hall", "split=test", "num_envs=2", "max_episodes=2",
            "progress=false", "env.extra.num_scenes=0", "env.extra.episodes_per_scene=2"]
    run = subprocess.run([str(venv / "bin" / "falcon-eval"), *args], cwd=empty_cwd, capture_output=True, text=True,
                         env=_env(empty_cwd.parent), timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert not (empty_cwd / "conf").exists()
    out = empty_cwd / "outputs" / "eval" / "astar_social-proc-hall_test_seed0"
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["num_episodes"] == 2 and summary["metrics"]["success"]["n"] == 2
    manifest = json.loads(next((empty_cwd.parent / "falcon-data" / "social-proc-hall").glob("test*/manifest.json"))
                          .read_text())
    assert [s["family"] for s in manifest["scenes"]] == ["castle"]
