"""The package's import graph: no module imports, directly or through others (lazily inside a
function included), a module that imports it back; importing the package loads no solver
library (CasADi, numba, Pinocchio)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[1] / "src" / "catheter_prbm"


def _modules() -> dict[str, tuple[Path, list[str]]]:
    modules = {}
    for path in SOURCE.rglob("*.py"):
        parts = list(path.relative_to(SOURCE.parent).with_suffix("").parts)
        package = parts[:-1]
        if parts[-1] == "__init__":
            parts = package = parts[:-1]
        modules[".".join(parts)] = (path, package)
    return modules


def _imports(name: str, modules: dict[str, tuple[Path, list[str]]]) -> set[str]:
    """Every module of the package ``name`` imports, anywhere in its code."""
    path, package = modules[name]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            target = ".".join(base + ([node.module] if node.module else []))
            for alias in node.names:
                candidate = f"{target}.{alias.name}"
                found.add(candidate if candidate in modules else target)
    return {module for module in found if module in modules and module != name}


def test_no_module_imports_one_that_imports_it_back():
    modules = _modules()
    graph = {name: _imports(name, modules) for name in modules}
    cycles = []
    for start in graph:  # a path from start back to start
        stack, seen = [(start, [start])], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    cycles.append([*path, start])
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, [*path, nxt]))
    assert not cycles, " -> ".join(cycles[0])


def test_importing_the_package_loads_no_solver_library():
    probe = (
        "import sys, catheter_prbm\n"
        "print(sorted(m for m in ('casadi', 'numba', 'pinocchio', 'mujoco') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
