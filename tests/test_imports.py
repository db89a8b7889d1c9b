"""The package's modules import alone, and their dependencies flow one way:
no cycle, the configuration at the bottom, the physics below the drivers."""

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "emps_jax"
MODULES = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__")
# the step and what it is made of never reach up to the drivers
PHYSICS = {
    "state",
    "kernels",
    "adjoints",
    "rigid",
    "bearings",
    "params",
    "neighbours",
    "fluid",
}
DRIVERS = {"build", "rollout", "batch", "design", "io", "cli", "commands"}


def package_imports(module: str) -> set[str]:
    """The package modules that ``module`` imports, at the top or inside a
    function (``from . import x``, ``from .x import y``)."""
    tree = ast.parse((PACKAGE / f"{module}.py").read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                found.add(node.module.split(".")[0])
            else:
                found.update(a.name for a in node.names)
    return found & set(MODULES)


def test_dependencies_form_no_cycle_and_flow_one_way():
    graph = {m: package_imports(m) for m in MODULES}
    order, state = [], {}

    def visit(m, path):
        if state.get(m) == "done":
            return
        assert state.get(m) != "open", f"import cycle: {' -> '.join(path + [m])}"
        state[m] = "open"
        for d in sorted(graph[m]):
            visit(d, path + [m])
        state[m] = "done"
        order.append(m)

    for m in MODULES:
        visit(m, [])
    print("dependency order:", " ".join(order))
    assert graph["config"] == set()  # the configuration knows no module
    assert "bridge" not in graph["scene"] | graph["config"]  # bridge builds on them
    for m in PHYSICS:
        assert not graph[m] & DRIVERS, f"{m} imports {graph[m] & DRIVERS}"


ALONE = """
import importlib, sys
for name in sys.argv[1:]:
    for loaded in [m for m in sys.modules if m.startswith("emps_jax")]:
        del sys.modules[loaded]
    importlib.import_module(f"emps_jax.{name}")
    print("imported alone:", name)
"""


def test_every_module_imports_alone():
    """Each module imported with no other module of the package loaded (the
    package's entries in sys.modules cleared before each; third-party
    modules such as jax stay loaded, so that one interpreter serves all)."""
    out = subprocess.run(
        [sys.executable, "-c", ALONE, *MODULES],
        check=True,
        timeout=300,
        capture_output=True,
        text=True,
    )
    assert out.stdout.count("imported alone:") == len(MODULES)
