"""The floors of the house (ARCHITECTURE.md): each imports only from floors below it, with no circles.

Every ``import`` statement of every module under ``falcon/`` counts, including
those inside functions (a lazy import still ties the two modules together).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "falcon"

# Floor of each part of the package, lowest first; a module's floor is its longest matching prefix.
FLOORS = {
    "falcon": 0, "falcon.errors": 0, "falcon.atomic": 0, "falcon.keys": 0,  # base: names, errors, atomic writes
    "falcon.sim": 1,  # the simulator core: arrays only
    "falcon.envs": 2, "falcon.modules": 2, "falcon.losses": 2,  # building blocks: TorchRL env, modules, losses
    "falcon.runfiles": 2, "falcon.checkpoints": 2, "falcon.auxiliary": 2, "falcon.pretrained": 2,
    "falcon.trainer": 3, "falcon.baselines": 3, "falcon.evaluation": 3, "falcon.reporting": 3, "falcon.viz": 3,
    "falcon.cli": 4,  # entry points
}
# Same-floor edges that must not exist (the orchestration floor's parts stay independent of the trainer).
FORBIDDEN = (("falcon.evaluation", "falcon.trainer"), ("falcon.reporting", "falcon.trainer"),
             ("falcon.baselines", "falcon.trainer"), ("falcon.modules", "falcon.envs"), ("falcon.losses", "falcon.envs"))
# What the simulator core may not import, directly or through anything it imports.
HEAVY = ("torch", "torchrl", "tensordict", "gymnasium", "hydra", "omegaconf", "rerun")


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str) -> tuple[set[str], set[str]]:
    """(falcon modules, other top-level packages) that module ``name`` imports anywhere in its body."""
    path = MODULES[name]
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    ours, others = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            # "from falcon.x import y" imports falcon.x.y when y is a module, else falcon.x
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        else:
            continue
        for target in targets:
            if target == "falcon" or target.startswith("falcon."):
                while target not in MODULES:  # "import falcon.x.y as z" names a module; attributes fall back
                    target = target.rpartition(".")[0]
                if target != name:
                    ours.add(target)
            else:
                others.add(target.split(".")[0])
    return ours, others


GRAPH = {name: imports_of(name) for name in MODULES}


def floor_of(name: str) -> tuple[str, int]:
    prefix = max((p for p in FLOORS if name == p or name.startswith(p + ".")), key=len, default=None)
    if prefix is None:
        pytest.fail(f"{name} is on no floor: add its package to FLOORS in {Path(__file__).name} and ARCHITECTURE.md")
    return prefix, FLOORS[prefix]


def test_every_module_imports_only_from_its_floor_or_below():
    upward = []
    for name, (ours, _) in GRAPH.items():
        _, floor = floor_of(name)
        upward += [f"{name} (floor {floor}) -> {t} (floor {floor_of(t)[1]})" for t in sorted(ours) if floor_of(t)[1] > floor]
    assert not upward, "imports reaching up a floor:\n" + "\n".join(upward)


def test_no_forbidden_sideways_imports():
    bad = [f"{name} -> {t}" for name, (ours, _) in GRAPH.items() for t in sorted(ours)
           for src, dst in FORBIDDEN if (name == src or name.startswith(src + ".")) and (t == dst or t.startswith(dst + "."))]
    assert not bad, "\n".join(bad)


def test_no_import_circles():
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(GRAPH[node][0]):
            if nxt.startswith(node + ".") or node.startswith(nxt + "."):
                continue  # a package and its own submodules (an __init__ re-export) are one unit
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [])
    assert not cycles, "import circles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_the_simulator_core_imports_no_torch_gymnasium_or_hydra():
    bad = [f"{name} imports {pkg}" for name, (_, others) in GRAPH.items() if name.startswith("falcon.sim")
           for pkg in sorted(others) if pkg in HEAVY]
    assert not bad, "\n".join(bad)


def test_the_import_walk_sees_known_edges():
    """Guards the walker itself: edges that exist must be found, or the tests above prove nothing."""
    assert "falcon.sim.simulator" in GRAPH["falcon.envs.socialnav_env"][0]
    assert "falcon.sim.scenes.topdown" in GRAPH["falcon.sim.scenes.loading"][0]
    assert "torch" in GRAPH["falcon.envs.socialnav_env"][1]


def test_importing_every_core_module_leaves_torch_and_gymnasium_out():
    core = sorted(n for n in MODULES if n.startswith("falcon.sim"))
    code = ("import sys\n" + "".join(f"import {n}\n" for n in core)
            + "print(','.join(m for m in ('torch', 'gymnasium', 'tensordict', 'torchrl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"importing the simulator core imported: {out.stdout.strip()}"
