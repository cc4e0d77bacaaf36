"""``falcon/SocialNav-v0`` is registered on ``import falcon`` (either order); the core still never imports gymnasium."""

from __future__ import annotations

import subprocess
import sys

import pytest

# Reaching the env's constructor proves the id resolved to falcon's entry point; the
# bad option stops it before any dataset is built.
MAKE = ("try:\n"
        "    gymnasium.make({id!r}, no_such_option=1)\n"
        "except Exception as err:\n"
        "    print(type(err).__name__, err)\n")


def run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.parametrize("imports", ["import falcon\nimport gymnasium\n", "import gymnasium\nimport falcon\n",
                                     "import falcon.sim.simulator\nimport gymnasium\n"])
def test_make_finds_the_id_after_a_plain_import_falcon(imports):
    printed = run(imports + MAKE.format(id="falcon/SocialNav-v0"))
    assert printed.startswith("FalconInputError") and "no_such_option" in printed, printed


def test_the_module_form_of_the_id_needs_no_import_of_falcon():
    printed = run("import gymnasium\n" + MAKE.format(id="falcon:falcon/SocialNav-v0"))
    assert printed.startswith("FalconInputError") and "no_such_option" in printed, printed


def test_the_simulator_core_still_leaves_gymnasium_and_torch_out():
    printed = run("import sys\nimport falcon\nimport falcon.sim.simulator\n"
                  "print(sorted(m for m in ('gymnasium', 'torch') if m in sys.modules))")
    assert printed == "[]"


def test_gymnasium_loaded_through_the_hook_is_whole():
    printed = run("import falcon, importlib.resources as r\nimport gymnasium, gymnasium.spaces\n"
                  "print(gymnasium.__spec__.name, r.files('gymnasium').joinpath('__init__.py').is_file(),"
                  " 'falcon/SocialNav-v0' in gymnasium.registry)")
    assert printed == "gymnasium True True"
