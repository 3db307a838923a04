"""Report plots count targets in whole numbers; a report's robot fingerprint is the protocol's."""

from __future__ import annotations

import json

import pytest

import dhkit
from dhkit.reports import plots
from dhkit.reports.grid import solve_grid
from dhkit.reports.grid_files import write_report
from dhkit.solvers import base
from tests.solverutil import TINY


@pytest.fixture(autouse=True)
def tiny_and_cache(monkeypatch, tmp_path_factory):
    monkeypatch.setitem(base._BUILTIN, "tiny", TINY)
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture
def small_result(tiny_and_cache):
    return solve_grid(dhkit.load_robot("scara"), "tiny", n=2)  # 8 targets: matplotlib would tick at 0.5


@pytest.mark.parametrize("plot", ["grid_time_distribution", "grid_excess_histogram"])
def test_count_axes_have_integer_ticks(small_result, monkeypatch, tmp_path, plot):
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or path)
    getattr(plots, plot)(small_result, tmp_path / "p.png")
    counts = figures[0].axes[0]  # the histogram: targets per bin
    ticks = [t for t in counts.get_yticks() if counts.get_ylim()[0] <= t <= counts.get_ylim()[1]]
    assert len(ticks) >= 2 and all(float(t).is_integer() for t in ticks), ticks


def test_summary_fingerprint_is_the_protocols(small_result, tmp_path):
    from dhkit.net.protocol import robot_fingerprint

    files = write_report(small_result, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert files and summary["robot_fingerprint"] == robot_fingerprint(dhkit.load_robot("scara"))
