"""The package's layering, read from its source: every import of a jaxplace module,
at module level and inside functions, goes down the layers (or stays in one), no two
modules import each other through any chain, no module takes a private name (``_x``)
of another, and only the command line (``jaxplace/cli/``) parses arguments.

Layers, bottom up, one folder (or top-level module) each (docs/architecture.md):

0. ``base``: what everything else stands on;
1. ``core``: the planner core;
2. ``formats``, ``envs``, ``datasets``: host I/O and data;
3. ``sim``, ``robot``: the closed-loop simulation; the planner on a robot;
4. ``evaluation``: evaluation, sweeps, tuning, batched planning;
5. ``cli``, ``plots``, ``demo``, ``ros``: the edge.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from tests.fixtures import ROOT

PACKAGE = ROOT / "jaxplace"

LAYERS = {
    "base": 0,
    "core": 1,
    "formats": 2,
    "envs": 2,
    "datasets": 2,
    "sim": 3,
    "robot": 3,
    "evaluation": 4,
    "cli": 5,
    "plots": 5,
    "demo": 5,
    "ros": 5,
}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layer(mod: str) -> int:
    parts = mod.split(".")
    if len(parts) == 1:  # the package's public face re-exports the core
        return 1
    return LAYERS[parts[1]]


def imports(path: Path, known: set[str]) -> list[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) for every jaxplace import."""
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("jaxplace"):
                    out.append((a.name, None, node.lineno))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxplace") and not node.level:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                if sub in known:  # ``from jaxplace.sim import world``: a module
                    out.append((sub, None, node.lineno))
                else:
                    out.append((node.module, a.name, node.lineno))
    return out


def private_attribute_uses(path: Path, known: set[str]) -> list[tuple[str, int]]:
    """``alias._name`` where ``alias`` is an imported jaxplace module."""
    tree = ast.parse(path.read_text(), str(path))
    aliases = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("jaxplace"):
                    aliases.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxplace"):
            for a in node.names:
                if f"{node.module}.{a.name}" in known:
                    aliases.add(a.asname or a.name)
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            if isinstance(node.value, ast.Name) and node.value.id in aliases:
                bad.append((f"{node.value.id}.{node.attr}", node.lineno))
    return bad


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        for target, _, _ in imports(path, known):
            while target not in known and "." in target:
                target = target.rsplit(".", 1)[0]
            if target != mod and target != "jaxplace":
                edges[mod].add(target)
    return edges


def test_every_module_has_a_layer():
    for mod in modules():
        layer(mod)  # KeyError names a module missing from LAYERS


#: Up-imports the public face makes on purpose: ``jaxplace.Planner`` (the online
#: planner of ``robot``), named lazily by the face's module ``__getattr__`` so that
#: ``import jaxplace`` stays the planner core's import.
FACE_LAZY = {"jaxplace.robot.online"}


def test_imports_go_down_the_layers():
    bad = []
    for mod, targets in graph().items():
        for t in targets:
            if mod == "jaxplace" and t in FACE_LAZY:
                continue
            if layer(t) > layer(mod):
                bad.append(f"{mod} (layer {layer(mod)}) imports {t} (layer {layer(t)})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    edges = graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                cycle = stack[stack.index(t) :] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)


def test_no_private_names_across_modules():
    mods = modules()
    known = set(mods)
    bad = []
    for mod, path in mods.items():
        for target, name, line in imports(path, known):
            if name is not None and name.startswith("_") and not name.startswith("__"):
                bad.append(f"{mod}:{line} imports {target}.{name}")
        for use, line in private_attribute_uses(path, known):
            bad.append(f"{mod}:{line} uses {use}")
    assert not bad, "\n".join(bad)


def argparse_imports(path: Path) -> list[int]:
    """Lines of ``path`` that import ``argparse`` (at module level or inside functions)."""
    tree = ast.parse(path.read_text(), str(path))
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "argparse" for a in node.names):
            lines.append(node.lineno)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "argparse":
            lines.append(node.lineno)
    return lines


def test_only_the_command_line_parses_arguments():
    bad = []
    for mod, path in modules().items():
        if mod != "jaxplace.cli" and not mod.startswith("jaxplace.cli."):
            bad += [f"{mod}:{line} imports argparse" for line in argparse_imports(path)]
    assert not bad, "\n".join(bad)


def test_the_checks_see_a_violation(tmp_path, monkeypatch):
    """The walker finds imports inside functions, cycles, private names and argparse."""
    pkg = tmp_path / "jaxplace"
    (pkg / "sim").mkdir(parents=True)
    (pkg / "base").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "base" / "__init__.py").write_text("")
    (pkg / "base" / "grid.py").write_text("def f():\n    from jaxplace.sim import loop\n    return loop._x\n")
    (pkg / "sim" / "__init__.py").write_text("")
    (pkg / "sim" / "loop.py").write_text(
        "from jaxplace.base.grid import _y\nimport jaxplace.base.grid\n\ndef g():\n    import argparse\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    edges = graph()
    assert edges["jaxplace.base.grid"] == {"jaxplace.sim.loop"} and edges["jaxplace.sim.loop"] == {"jaxplace.base.grid"}
    with pytest.raises(AssertionError, match="layer 0.*imports jaxplace.sim.loop"):
        test_imports_go_down_the_layers()
    with pytest.raises(pytest.fail.Exception, match="import cycle"):
        test_no_import_cycles()
    with pytest.raises(AssertionError, match=r"loop\._x"):
        test_no_private_names_across_modules()
    with pytest.raises(AssertionError, match=r"jaxplace.sim.loop:5 imports argparse"):
        test_only_the_command_line_parses_arguments()
