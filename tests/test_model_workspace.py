"""The workspace box, its target grid and the grid's warm visiting order."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import dhkit
from dhkit.model import workspace as wsmod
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


# ---- the disk cache ------------------------------------------------------------------------------


@pytest.fixture()
def counted(monkeypatch, tmp_path):
    """The cache in a fresh folder, and a count of the boxes actually computed."""
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path))
    calls = []
    real = wsmod.sample_workspace

    def sample(chain, *args, **kwargs):
        calls.append(chain.name)
        return real(chain, *args, **kwargs)

    monkeypatch.setattr(wsmod, "sample_workspace", sample)
    return calls


def test_a_box_is_computed_once_then_read_back_bit_for_bit(counted, tmp_path):
    first = dhkit.load_robot("youbot").workspace
    again = dhkit.load_robot("youbot").workspace  # a new Robot: its cached_property is empty
    assert counted == ["youbot"] and len(list((tmp_path / "workspace").glob("*.json"))) == 1
    assert np.array_equal(first.lower, again.lower) and np.array_equal(first.upper, again.upper)
    assert first.reach == again.reach and not again.lower.flags.writeable


def test_another_arm_or_other_limits_are_not_served_the_cached_box(counted, tmp_path):
    text = (ROOT / "robots" / "youbot.xml").read_text(encoding="utf-8")
    narrow = tmp_path / "narrow.xml"
    narrow.write_text(text.replace('min="-169" max="169"', 'min="-10" max="10"'), encoding="utf-8")
    longer = tmp_path / "longer.xml"
    longer.write_text(text.replace('a="0.155"', 'a="0.255"'), encoding="utf-8")
    boxes = [dhkit.load_robot(str(p)).workspace for p in ("youbot", narrow, longer)]
    assert len(counted) == 3 and len(list((tmp_path / "workspace").glob("*.json"))) == 3
    assert boxes[2].reach > boxes[0].reach + 0.09  # the longer link is seen, not the cached youbot
    renamed = tmp_path / "renamed.xml"  # a name or a comment is not kinematics: the same box
    renamed.write_text(text.replace('name="youbot"', 'name="other"', 1), encoding="utf-8")
    assert dhkit.load_robot(str(renamed)).workspace.reach == boxes[0].reach and len(counted) == 3


def test_a_damaged_or_unwritable_cache_is_recomputed_not_an_error(counted, tmp_path, monkeypatch):
    box = dhkit.load_robot("scara").workspace
    (path,) = (tmp_path / "workspace").glob("*.json")
    path.write_text('{"lower": [0, 0', encoding="utf-8")  # cut short
    assert np.array_equal(dhkit.load_robot("scara").workspace.upper, box.upper) and len(counted) == 2
    blocked = tmp_path / "file"
    blocked.write_text("not a folder", encoding="utf-8")
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(blocked))
    assert np.array_equal(dhkit.load_robot("scara").workspace.lower, box.lower) and len(counted) == 3


def test_dhkit_robots_computes_no_box_the_second_time(counted):
    from typer.testing import CliRunner

    from dhkit_cli.main import app

    first = CliRunner().invoke(app, ["robots", "--json"])
    assert first.exit_code == 0, first.output
    computed = len(counted)
    assert computed == len(dhkit.shipped_robots())
    second = CliRunner().invoke(app, ["robots", "--json"])
    assert second.exit_code == 0 and second.output == first.output and len(counted) == computed
