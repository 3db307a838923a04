"""The server at an arm's rate: 500 Hz with memetic on ur5e delivers commands to a driving view; the
loop benchmark's table builds from what the driving view saw (benchmarks/loop.py).

No timing assertions (the machine is shared): only that commands computed from the inputs arrive, in
order, and that the figures and the table come out of a short run.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from netutil import run

import dhkit
from dhkit.net.server import ControlServer, ServerConfig

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture(scope="module")
def loop_bench():
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location("loop_bench", BENCH / "loop.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.path.remove(str(BENCH))


@pytest.fixture(scope="module")
def ur5e():
    return dhkit.load_robot("ur5e")


def test_500hz_memetic_ur5e_drives_the_view_and_the_table_builds(ur5e, loop_bench):
    rows = [("position", "pose"), ("velocity", "pos")]

    async def main():
        server = ControlServer(ur5e, solver="memetic", config=ServerConfig(port=0, rate=500.0))
        ticks = []
        tick = server._tick

        async def timed_tick(dt):  # the tick times the table's interval columns need (before start: the loop
            ticks.append((time.monotonic(), 0.0, 0.0, 0.0, 0.0, 0.0))  # takes the method when it starts)
            await tick(dt)

        server._tick = timed_tick
        await server.start()
        try:
            port = server.address[1]
            out = await loop_bench.drive_rows(ur5e, port, 500.0, rows, 1.0)
            return out, np.array(ticks), dict(server.stats)
        finally:
            await server.stop()

    out, ticks, stats = run(main())
    assert stats["ticks"] > 0
    for row in out:
        # commands computed from this row's inputs reached the driving view, none lost on the way
        assert row["received"] > 0 and np.isfinite(row["latency"]).any(), row
        assert row["missed"] == 0, row
        row.update(loop_bench.tick_figures(ticks, row["window"], 1.0 / 500.0))
        row["robot"] = "ur5e"
        assert row["ticks"] > 2 and row["p50"] > 0
    from rich.console import Console

    console = Console(width=200, record=True)
    console.print(loop_bench.table(out, 500.0, 0, "memetic"))
    text = console.export_text()
    assert "ur5e" in text and "position" in text and "velocity" in text and "pose" in text
