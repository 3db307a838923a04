"""The workspace box, its target grid and the grid's warm visiting order."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from dhkit.model.workspace import Workspace, snake_order

ROOT = Path(__file__).resolve().parents[1]


def _definitions(name: str) -> list[str]:
    found = []
    for folder in ("dhkit", "cli", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            found += [f"{path.relative_to(ROOT)}:{node.lineno}" for node in ast.walk(tree)
                      if isinstance(node, ast.FunctionDef) and node.name == name]
    return found


def test_the_snake_order_is_written_once():
    # grid reports, the bench, studies and benchmarks/solvers_quick.py all walk the same path
    assert _definitions("snake_order") == ["dhkit/model/workspace.py:" + str(snake_order.__code__.co_firstlineno)]


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_the_snake_order_steps_one_grid_cell_at_a_time(n):
    ws = Workspace(lower=np.zeros(3), upper=np.full(3, n - 1.0), reach=1.0)
    walk = ws.grid(n)[snake_order(n)]
    assert sorted(snake_order(n).tolist()) == list(range(n**3))
    assert np.all(np.abs(np.diff(walk, axis=0)).sum(axis=1) == 1.0)
