"""Study throughput on Dask: cells per second on 1 and 2 workers, and the engine's overhead per task.

    .venv/bin/python benchmarks/sweep.py                  # 512 targets, batches of 8, 32 and 128
    .venv/bin/python benchmarks/sweep.py --targets 256 --batches 32

Each cell is the paper's GA (125 individuals) on the youBot with a fixed budget of generations
(``target_cost = 0``: every target runs all of them), so every cell costs the same work. Per run:
wall time of the cells on the engine (workers started and warmed up beforehand), cells/s, the
speed-up of 2 workers over 1 (goal >= 1.8), and the engine's overhead per task:
``(wall x workers - sum of the solves' own times) / cells`` against the mean task time (goal <= 5 %).
Goals: on an idle 2-core machine. The load average is printed with the table: on a shared machine
the second worker competes with other jobs and the figures say so.
"""

from __future__ import annotations

import argparse
import os
import time

from rich.console import Console
from rich.table import Table

from dhkit.parallel import Executor
from dhkit.sweeps.cells import study_cells
from dhkit.sweeps.runner import run_cell
from dhkit.sweeps.study import parse_study

STUDY = """
robots = ["youbot"]
batch = {batch}
[targets]
random = {targets}
seed = 7
[[solvers]]
name = "ga"
max_generations = {generations}
target_cost = 0.0
time_limit = 60.0
"""


def _warm(cell) -> int:
    """Run once on every worker before timing: loads the robot and builds the solver (worker_cache)."""
    run_cell(cell)
    return os.getpid()


def measure(workers: int, cells) -> dict:
    with Executor(workers=workers) as ex:
        ex.client.run(_warm, cells[0])
        start = time.perf_counter()
        own = 0.0
        for done in ex.map(run_cell, cells):
            if done.error is not None:
                raise RuntimeError(done.error)
            own += sum(done.result["time_s"])
        wall = time.perf_counter() - start
    n = len(cells)
    overhead = (wall * workers - own) / n
    return {"workers": workers, "cells": n, "wall": wall, "rate": n / wall, "task": own / n, "overhead": overhead}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=512)
    parser.add_argument("--batches", type=int, nargs="+", default=[8, 32, 128], help="targets per cell")
    parser.add_argument("--generations", type=int, default=40)
    args = parser.parse_args()
    console = Console(width=150)  # the whole table also in a log or a pipe
    table = Table(title=f"dhkit sweep on Dask: {args.targets} targets, GA 125 x {args.generations} generations each",
                  title_justify="left")
    for col in ("targets/cell", "workers", "cells", "wall [s]", "cells/s", "speed-up", "task [ms]",
                "overhead/task [ms]", "overhead %"):
        table.add_column(col, justify="right")
    load_before = os.getloadavg()[0]
    for batch in args.batches:
        study = parse_study(STUDY.format(batch=batch, targets=args.targets, generations=args.generations))
        cells = study_cells(study)
        one = measure(1, cells)
        two = measure(2, cells)
        for r in (one, two):
            table.add_row(
                str(batch), str(r["workers"]), str(r["cells"]), f"{r['wall']:.2f}", f"{r['rate']:.2f}",
                f"{r['rate'] / one['rate']:.2f}x", f"{r['task'] * 1e3:.1f}", f"{r['overhead'] * 1e3:.1f}",
                f"{100 * r['overhead'] / r['task']:.1f} %",
            )  # fmt: skip
    table.caption = (
        f"load average (1 min) before / after: {load_before:.2f} / {os.getloadavg()[0]:.2f} on {os.cpu_count()} "
        "cores. overhead = (wall x workers - the solves' own time) / cells: scheduling, pickling, result transfer "
        "and any time the workers waited for a core."
    )
    table.caption_justify = "left"
    console.print(table)


if __name__ == "__main__":
    main()
