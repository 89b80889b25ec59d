"""The rooms import downward only, and every module imports on its own, in any order."""

import ast
import subprocess
import sys
from pathlib import Path

import fieldscout

PACKAGE = Path(fieldscout.__file__).parent

#: Modules any room may use.
BASE = {"errors", "validation", "_io", "_numba_cache", "_threads"}
#: Room -> the rooms it may import (besides BASE). Lowest rooms first.
ALLOWED = {
    "grid": set(),
    "costs": {"grid"},
    "mrf": {"grid"},
    "quality": {"grid", "mrf"},
    "planning": {"grid", "costs"},
    "strategies": {"grid", "costs", "mrf", "quality", "planning"},
    "autopilot": set(),
    "geo": {"grid", "mrf", "autopilot"},
    "plotting": {"grid"},
    "fields": {"grid"},
    "baselines": {"grid"},
    "data": set(),
    "mission": {"grid", "costs", "mrf", "quality", "planning", "strategies", "geo", "autopilot", "plotting",
                "baselines"},
    "experiments": {"grid", "costs", "mrf", "quality", "planning", "strategies", "geo", "autopilot", "plotting",
                    "mission", "fields", "baselines"},
}


def _room(module: str) -> str:
    return module.split(".")[1] if module.count(".") >= 1 else ""


def _modules() -> list[str]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join(parts))
    return out


def _imports(module: str) -> set[str]:
    """Fully qualified fieldscout modules that ``module`` imports (at any depth of its code)."""
    path = PACKAGE.parent / Path(*module.split("."))
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("fieldscout")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("fieldscout"):
                found.add(target)
                if not node.module or target.count(".") == 0:  # from . import mrf, geo
                    found |= {f"{target}.{a.name}" for a in node.names}
    return found


def test_every_room_imports_downward_only():
    upward = []
    for module in _modules():
        room = _room(module)
        if room in ("", "cli", "__main__") or room in BASE:
            continue
        assert room in ALLOWED, f"{module}: room {room!r} is not in the architecture's list"
        for target in _imports(module):
            other = _room(target)
            if other in ("", room) or other in BASE:
                continue
            if other not in ALLOWED[room]:
                upward.append(f"{module} imports {target}")
    assert not upward, "imports against the rooms' order:\n" + "\n".join(upward)


def test_the_architecture_check_sees_an_upward_import(tmp_path):
    """The check above would fail on the defect that issue 12 found (strategies importing mission)."""
    src = "from ..mission.costs import CostModel\n"
    tree = ast.parse(src)
    node = tree.body[0]
    assert isinstance(node, ast.ImportFrom) and node.level == 2
    base = "fieldscout.strategies".split(".")[: 2 - node.level + 1]
    target = ".".join([*base, node.module])
    assert _room(target) == "mission" and "mission" not in ALLOWED["strategies"]


SCRIPT = """
import importlib, random, sys
modules = sys.argv[1:]
def fresh():
    for name in [m for m in sys.modules if m == "fieldscout" or m.startswith("fieldscout.")]:
        del sys.modules[name]
for m in modules:                       # each module first, in a clean import state
    fresh(); importlib.import_module(m)
rooms = sorted({".".join(m.split(".")[:2]) for m in modules if m.count(".")})
for order in (rooms, rooms[::-1], random.Random(1).sample(rooms, len(rooms))):
    fresh()
    for m in order:
        importlib.import_module(m)
print("ok", len(modules))
"""


def test_every_module_imports_alone_and_in_any_order():
    mods = [m for m in _modules() if not m.endswith("__main__")]
    out = subprocess.run([sys.executable, "-c", SCRIPT, *mods], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == f"ok {len(mods)}"
