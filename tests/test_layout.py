"""The package's architecture as its imports show it: the layers of docs/architecture.md."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "naogait_jax"
MAX_LINES, MAX_CLI_LINES = 600, 400

# Which subpackages each may import (besides itself and the shared top-level modules).
ALLOWED = {
    "gait": set(),
    "optim": set(),
    "reference": {"gait"},
    "sim": {"gait"},
    "contrib": {"gait"},
    "app": {"gait", "optim", "sim"},
}
SHARED = {"naogait_jax", "naogait_jax.sharding", "naogait_jax.xla_options"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PKG.rglob("*.py"):
        parts = path.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every naogait_jax module ``name`` imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in found if m in modules and m != name}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {n: _imports(n, p, modules) for n, p in modules.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of the graph (a list of modules), or None. Package __init__ modules are
    left out: importing a submodule runs its package's __init__, which is not an import of it."""
    nodes = {n for n in graph if n.count(".") > 1 or n in SHARED - {"naogait_jax"}}
    state: dict[str, int] = {}

    def visit(n, stack):
        state[n] = 1
        for m in sorted(graph[n] & nodes):
            if state.get(m) == 1:
                return [*stack[stack.index(m) :], m]
            if m not in state and (c := visit(m, [*stack, m])):
                return c
        state[n] = 2
        return None

    for n in sorted(nodes):
        if n not in state and (c := visit(n, [n])):
            return c
    return None


def test_no_import_circle() -> None:
    assert _cycle(_graph()) is None, _cycle(_graph())


def test_the_circle_check_finds_a_circle() -> None:
    g = {"naogait_jax.gait.a": {"naogait_jax.gait.b"}, "naogait_jax.gait.b": {"naogait_jax.gait.a"}}
    assert _cycle(g) == ["naogait_jax.gait.a", "naogait_jax.gait.b", "naogait_jax.gait.a"]


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_subpackages_import_only_the_layers_below(package: str) -> None:
    bad = []
    for name, deps in _graph().items():
        if not name.startswith(f"naogait_jax.{package}"):
            continue
        for d in deps - SHARED:
            sub = d.split(".")[1]
            if sub != package and sub not in ALLOWED[package]:
                bad.append(f"{name} -> {d}")
    assert not bad, bad


def test_reference_imports_only_robot() -> None:
    g = _graph()
    deps = set().union(*(v for k, v in g.items() if k.startswith("naogait_jax.reference")))
    assert {d for d in deps if not d.startswith("naogait_jax.reference")} <= {
        "naogait_jax.gait",
        "naogait_jax.gait.robot",
    }


def test_module_sizes() -> None:
    sizes = {n: len(p.read_text().splitlines()) for n, p in _modules().items()}
    assert sizes["naogait_jax.app.cli"] <= MAX_CLI_LINES, sizes["naogait_jax.app.cli"]
    assert {n: s for n, s in sizes.items() if s > MAX_LINES} == {}


def test_import_loads_no_pallas_triton_or_contrib() -> None:
    code = (
        "import sys, jax; before = set(sys.modules); import naogait_jax; "
        "new = set(sys.modules) - before; "
        "print(sorted(m for m in new if 'pallas' in m or 'triton' in m or 'contrib' in m"
        " and m.startswith('naogait_jax')))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "[]", r.stdout
