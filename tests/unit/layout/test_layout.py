"""The package's shape: layers without cycles, no private reach-ins, small
modules and functions, and hand-overs to the second thread only through an
executor that the caller passes."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[3] / "hlle_uv"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules():
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


MODULES = _modules()
TREES = {name: ast.parse(path.read_text(encoding="utf-8")) for name, path in MODULES.items()}


def _imports(name):
    """(module imported, name imported or None) for every import in ``name``, at any depth."""
    for node in ast.walk(TREES[name]):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("hlle_uv"):
            for alias in node.names:
                yield node.module, alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("hlle_uv"):
                    yield alias.name, None


def test_the_package_has_modules_to_check():
    assert len(MODULES) > 40 and "hlle_uv.pipeline" in MODULES


def test_no_import_cycle():
    graph = {name: set() for name in MODULES}
    for name in MODULES:
        for module, imported in _imports(name):
            target = f"{module}.{imported}" if f"{module}.{imported}" in MODULES else module
            if target in MODULES and target != name:
                graph[name].add(target)
    state = {}

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                cycle = path[path.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_no_module_imports_another_module_s_private_names():
    reached = []
    for name in MODULES:
        aliases = {}
        for module, imported in _imports(name):
            if imported is None:
                continue
            if f"{module}.{imported}" in MODULES:
                aliases[imported] = f"{module}.{imported}"
            elif imported.startswith("_") and not imported.startswith("__"):
                reached.append(f"{name}: from {module} import {imported}")
        for node in ast.walk(TREES[name]):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                reached.append(f"{name}: {aliases[node.value.id]}.{node.attr}")
    assert not reached


def test_modules_and_functions_are_small():
    long_modules = [f"{name}: {len(path.read_text().splitlines())} lines"
                    for name, path in MODULES.items()
                    if len(path.read_text().splitlines()) > MAX_MODULE_LINES]
    long_functions = []
    for name, tree in TREES.items():
        lines = MODULES[name].read_text(encoding="utf-8").splitlines()
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                # A longer function says why in a comment on its first line.
                first = lines[node.body[0].lineno - 2].strip() if node.body else ""
                if length > MAX_FUNCTION_LINES and not first.startswith("#"):
                    long_functions.append(f"{name}.{node.name}: {length} lines")
    assert not long_modules
    assert not long_functions


def test_work_reaches_the_second_thread_only_through_a_passed_executor():
    """No module but execution.py makes a thread pool or holds one, and the
    process-wide executor is only a default where none is passed."""
    offenders = []
    for name, tree in TREES.items():
        if name == "hlle_uv.execution":
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                func = node.func
                called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
                if called in ("ThreadPoolExecutor", "Thread", "second_core", "on_second_core"):
                    offenders.append(f"{name}: {called}()")
    assert not offenders


def test_the_refine_modes_are_one_enum():
    """The modes are RefineMode's members, spelled nowhere else as strings
    (the hidden coarse mode included); users may give the first three."""
    from hlle_uv.errors import UsageError
    from hlle_uv.options import RefineMode

    assert RefineMode.choices() == ("isometric", "untangle", "none")
    assert RefineMode.parse("symmetric", internal=True) is RefineMode.COARSE
    with pytest.raises(UsageError):
        RefineMode.parse("symmetric")
    values = {mode.value for mode in RefineMode}

    def literal(node):
        return isinstance(node, ast.Constant) and node.value in values

    spelled = []
    for name, tree in TREES.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Compare) and any(
                    literal(side) for side in [node.left, *node.comparators]):
                spelled.append(f"{name}:{node.lineno}")
            if isinstance(node, ast.keyword) and node.arg == "mode" and literal(node.value):
                spelled.append(f"{name}:{node.value.lineno}")
    assert not spelled
