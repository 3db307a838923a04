"""dhkit's import graph: no circle, counting every import (module level, inside functions, type-only), and each
model and viz module imports cleanly as the first dhkit module of a fresh interpreter."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, tuple[Path, bool]]:
    """``{dotted name: (file, is a package)}`` of every module under dhkit/."""
    out = {}
    for path in sorted((ROOT / "dhkit").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if package else parts)] = (path, package)
    return out


def _imports(name: str, path: Path, package: bool, modules) -> set[str]:
    """The dhkit modules ``name`` imports anywhere in its file (a ``from a import b`` counts ``a.b`` when it
    is a module, else ``a``; relative imports resolved)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = name.split(".") if package else name.split(".")[:-1]
                here = here[: len(here) - (node.level - 1)]
                base = ".".join(here + ([base] if base else []))
            for alias in node.names:
                full = f"{base}.{alias.name}"
                if full in modules:
                    found.add(full)
                elif base in modules:
                    found.add(base)
    return found - {name}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as a sorted list."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_circle_through_a_function_level_import():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_dhkit():
    modules = _modules()
    assert "dhkit.model.robot" in modules and "dhkit.model.geometry" in modules
    graph = {name: _imports(name, path, package, modules) for name, (path, package) in modules.items()}
    assert _cycles(graph) == []
    # the zone value the file parser builds knows nothing of the robot or its geometry: its signed distance is
    # the compiled core's, which imports nothing of dhkit (it takes arrays)
    assert graph["dhkit.model.zones"] <= {"dhkit.model.keepout_core", "dhkit.model.keepout_arrays"}
    assert graph["dhkit.model.keepout_core"] == set()
    assert graph["dhkit.model.keepout_arrays"] == {"dhkit.model.keepout_core"}
    assert "dhkit.model.robot" not in graph["dhkit.model.geometry"]


def test_model_and_viz_modules_import_first_in_a_fresh_interpreter():
    """Each module as the first dhkit import (every dhkit module forgotten before the next): a circle hidden
    by import order would fail here with a partially initialised module."""
    names = [n for n in _modules() if n.startswith(("dhkit.model", "dhkit.viz")) or n == "dhkit.signals"]
    code = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    for key in [k for k in sys.modules if k == 'dhkit' or k.startswith('dhkit.')]:\n"
        "        del sys.modules[key]\n"
        "    importlib.import_module(name)\n"
        "    print('ok', name)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split().count("ok") == len(names)


# The layers of DESIGN.md, lowest first: a package imports only from layers below its own (the top-level
# modules errors, jsonable, tables, parallel, signals are the floor; the package facade dhkit/__init__.py
# may reach anything). Same-layer packages do not import each other.
LAYERS = (
    ("model", "sea"),
    ("solvers",),
    ("control",),
    ("sim", "devices"),
    ("net", "reports"),
    ("viz", "plc", "sweeps", "fmi"),
    ("live",),
)


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 2 and parts[1] not in {p for layer in LAYERS for p in layer}:
        return -1  # a top-level module (the floor)
    return next(i for i, layer in enumerate(LAYERS) if parts[1] in layer)


def test_layers_import_downwards_only():
    modules = _modules()
    packages = {name.split(".")[1] for name, (_, package) in modules.items() if package and name.count(".") == 1}
    assert packages == {p for layer in LAYERS for p in layer}, "a new package: give it its layer here"
    upward = []
    for name, (path, package) in modules.items():
        if name == "dhkit":
            continue
        for target in _imports(name, path, package, modules):
            if target == "dhkit" or target.split(".")[1] == name.split(".")[1]:
                continue
            if _layer(target) >= _layer(name) and not _layer(target) == _layer(name) == -1:
                upward.append(f"{name} -> {target}")
    assert upward == []
