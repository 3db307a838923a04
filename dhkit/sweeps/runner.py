"""Run a study's cells on Dask: one Parquet file per finished cell, resumable, each cell exactly once.

Layout of the output folder::

    cells/<key>.parquet   one cell's rows, written (atomically) as the cell finishes
    results.parquet       every row of the study's cells, in cell order (rebuilt at the end)
    failures.json         cells whose task raised (retried by the next run)
    cells/<key>.damaged   a stored cell that could not be read back (truncated, emptied): set aside, recomputed

Why Parquet (pyarrow): typed columns (a joint vector stays a list of float64, a bool stays a bool)
and one file per cell, written to a temporary name and renamed, so an interrupted run leaves either
a whole cell or none; a rerun lists ``cells/``, reads each stored cell back (a file damaged
afterwards, by a full disk or by hand, is set aside and computed again) and computes only the
missing keys. A CSV appended row by row would need its own locking and type guessing to get the
same guarantees.

Determinism: a cell's random numbers come from its ``setting_key`` and each target's index
(:mod:`dhkit.sweeps.study`); the solver is reset before each cold target and at the start of a warm
cell. With a budget in generations or iterations (and a generous ``time_limit``) the rows other than
``time_s`` are identical on any number of workers. Every row's ``stop`` says what stopped the solve:
``converged``, ``time_limit``, ``max_generations``, ``max_iterations``, ``stationary``, ...
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dhkit.jsonable import jsonable
from dhkit.sweeps.cells import Cell, study_cells
from dhkit.sweeps.study import Study

logger = logging.getLogger(__name__)
WARMUP_SEED = 2**31 - 1  # the throw-away warm-up solve's RNG; never a target's stream
COLUMNS = (
    "key", "robot", "fingerprint", "solver", "setting", "params", "target_set", "mode", "seed", "repetition",
    "batch", "index", "x", "y", "z", "error", "success", "iterations", "time_s", "reason", "stop", "q",
)  # fmt: skip


@dataclass(frozen=True)
class SweepOutcome:
    """What a run did: counts of cells, and where the results are."""

    cells: int
    computed: int  # cells computed by this run
    cached: int  # cells found finished in cells/ and not recomputed
    failed: int  # cells whose task raised (listed in failures.json; a rerun retries them)
    results: Path  # results.parquet
    out: Path
    failures: tuple[dict, ...] = ()
    interrupted: bool = False
    damaged: tuple[dict, ...] = ()  # stored cells that could not be read back: {"key", "error"}; recomputed

    def to_json(self) -> dict[str, Any]:
        return {
            "cells": self.cells, "computed": self.computed, "cached": self.cached, "failed": self.failed,
            "results": str(self.results), "out": str(self.out), "failures": list(self.failures),
            "damaged": list(self.damaged),
        }  # fmt: skip


# ---- one cell (runs on a worker) ----------------------------------------------------------------------
def _robot(cell: Cell):
    from dhkit import load_robot
    from dhkit.errors import DHKitError
    from dhkit.model.fingerprint import robot_key
    from dhkit.parallel import worker_cache

    def build():
        robot = load_robot(cell.robot_source)
        if robot_key(robot.spec) != cell.fingerprint:  # the file was edited after the study was expanded
            raise DHKitError(f"{cell.robot_source}: the robot file changed while the study ran; run it again")
        _ = robot.workspace  # computed once per worker, not inside a timed solve
        return robot

    # keyed by the robot itself, not only its file: an edited file (a moved zone) is another robot
    return worker_cache(("robot", cell.robot_source, cell.fingerprint), build)


def _solver(cell: Cell):
    from dhkit.parallel import worker_cache
    from dhkit.solvers import make_solver

    robot = _robot(cell)

    def build():
        solver = make_solver(cell.setting.name, robot, seed=cell.seed, **cell.setting.kwargs())
        if callable(getattr(solver, "prepare", None)):
            solver.prepare()  # one-time tables (the memetic archive), outside the timed solves
        ws = robot.workspace  # one throw-away solve, so lazy set-up is not charged to a target
        solver.rng = np.random.default_rng(WARMUP_SEED)
        solver.position(ws.upper + ws.extent, time_limit=min(solver.time_limit, 0.05))
        return solver

    return robot, worker_cache(("solver", cell.robot_source, cell.fingerprint, cell.setting, cell.seed), build)


def _stream(cell: Cell, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(cell.setting_key, 16), spawn_key=(int(index),)))


def run_cell(cell: Cell) -> dict[str, list]:
    """Solve a cell's targets; one row per target (columns :data:`COLUMNS`). Pure: same cell, same rows."""
    from dhkit.reports.grid import reason_kind

    robot, solver = _solver(cell)
    rows: dict[str, list] = {c: [] for c in COLUMNS}
    solver.reset()
    solver.rng = _stream(cell, cell.indices[0])  # a warm cell: one stream, from its first target
    params = json.dumps(jsonable(dict(cell.setting.params)), sort_keys=True)
    for index, point in zip(cell.indices, cell.points):
        if cell.mode == "cold":
            solver.reset()
            solver.rng = _stream(cell, index)
        res = solver.position(point)
        values = {
            "key": cell.key, "robot": cell.robot, "fingerprint": cell.fingerprint[:16], "solver": cell.setting.name,
            "setting": cell.setting.spec, "params": params, "target_set": cell.target_set, "mode": cell.mode,
            "seed": cell.seed, "repetition": cell.repetition, "batch": cell.batch, "index": int(index),
            "x": float(point[0]), "y": float(point[1]), "z": float(point[2]), "error": float(res.error),
            "success": bool(res.success), "iterations": int(res.iterations), "time_s": float(res.time_s),
            "reason": res.reason, "stop": reason_kind(res.reason), "q": [float(v) for v in res.q],
        }  # fmt: skip
        for c in COLUMNS:
            rows[c].append(values[c])
    return rows


# ---- storage ------------------------------------------------------------------------------------------
def _schema():
    import pyarrow as pa

    types = {
        "seed": pa.int64(), "repetition": pa.int64(), "batch": pa.int64(), "index": pa.int64(),
        "x": pa.float64(), "y": pa.float64(), "z": pa.float64(), "error": pa.float64(), "success": pa.bool_(),
        "iterations": pa.int64(), "time_s": pa.float64(), "q": pa.list_(pa.float64()),
    }  # fmt: skip
    return pa.schema([(c, types.get(c, pa.string())) for c in COLUMNS])


def cell_path(out: Path, key: str) -> Path:
    return out / "cells" / f"{key}.parquet"


def write_cell(out: Path, rows: dict[str, list]) -> Path:
    """One cell's rows to ``cells/<key>.parquet``, atomically (a temporary name, then a rename)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    key = rows["key"][0]
    path = cell_path(out, key)
    _write_atomically(pq, pa.table(rows, schema=_schema()), path, path.with_name(f".{key}.{os.getpid()}.tmp"))
    return path


def _write_atomically(pq, table, path: Path, tmp: Path) -> None:
    """``table`` to ``tmp``, then renamed to ``path``; interrupted (Ctrl-C, an error), the half-written
    temporary goes, so a folder holds whole cells only."""
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def finished_keys(out: Path) -> set[str]:
    """Keys of the cells whose results are stored in ``out/cells`` (not checked: see :func:`check_cell`)."""
    folder = out / "cells"
    return {p.stem for p in folder.glob("*.parquet")} if folder.is_dir() else set()


def check_cell(out: Path, cell: Cell) -> str | None:
    """Why the stored file of ``cell`` cannot be used (a truncated or emptied file, other rows), or ``None``.

    The whole file is read (a cell is a few kB): a file cut short, emptied by a full disk or edited
    by hand loses its footer or its rows, and the results table must not be built from it.
    """
    import pyarrow.parquet as pq

    path = cell_path(out, cell.key)
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ... for the ways a file can be damaged
        return " ".join(str(exc).split()) or type(exc).__name__
    if not table.schema.equals(_schema()):
        return "its columns are not a cell's"
    if table.num_rows != len(cell.indices) or set(table.column("key").to_pylist()) != {cell.key}:
        return f"{table.num_rows} rows where the cell has {len(cell.indices)} targets"
    return None


def _set_aside(out: Path, cell: Cell, error: str) -> dict:
    """Move a damaged cell file to ``cells/<key>.damaged`` (kept for a look, never read) and say why."""
    path = cell_path(out, cell.key)
    os.replace(path, path.with_suffix(".damaged"))
    logger.info("%s: damaged (%s); the cell is computed again", path, error)
    return {"key": cell.key, "error": error}


def read_results(out: Path, cells: list[Cell]):
    """The study's rows (a pyarrow Table) in cell order, from ``out/cells``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = [pq.read_table(cell_path(out, c.key)) for c in cells if cell_path(out, c.key).is_file()]
    if not tables:
        return _schema().empty_table()
    return pa.concat_tables(tables)


def write_results(out: Path, study: Study, cells: list[Cell]) -> Path:
    """``results.parquet``: every stored row of the study plus one ``param_<name>`` column per parameter."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = read_results(out, cells)
    params = [json.loads(p) for p in table.column("params").to_pylist()]
    names = list(dict.fromkeys(k for s in study.solvers for k, _ in s.params))
    for name in names:
        values = [p.get(name) for p in params]
        kinds = {type(v) for v in values if v is not None}
        if kinds <= {int, float} and float in kinds:
            values = [None if v is None else float(v) for v in values]
        elif len(kinds) > 1:
            values = [None if v is None else str(v) for v in values]
        table = table.append_column(f"param_{name}", pa.array(values))
    path = out / "results.parquet"
    _write_atomically(pq, table, path, out / f".results.{os.getpid()}.tmp")
    return path


# ---- the study ----------------------------------------------------------------------------------------
def run_study(
    study: Study,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    executor=None,
    progress: Callable[[int, int, int], None] | None = None,
    on_cell: Callable[[Cell, Path], None] | None = None,
) -> SweepOutcome:
    """Run the cells of ``study`` not yet stored in ``out``; write each as it finishes, then ``results.parquet``.

    ``executor``: an open :class:`~dhkit.parallel.Executor` (else one is opened with ``workers``
    or ``scheduler``). ``progress(done, total, failed)`` after each cell (and once at the start);
    ``on_cell(cell, path)`` after each computed cell is stored. Ctrl-C (``KeyboardInterrupt``) stops
    at once; the cells stored so far are kept and a rerun skips them.
    """
    from dhkit.parallel import Executor

    out = Path(out)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    cells = study_cells(study)
    done_keys = finished_keys(out)
    damaged = []
    for cell in cells:
        if cell.key in done_keys and (error := check_cell(out, cell)) is not None:
            damaged.append(_set_aside(out, cell, error))
            done_keys.discard(cell.key)
    todo = [c for c in cells if c.key not in done_keys]
    cached = len(cells) - len(todo)
    computed = 0
    failures: list[dict] = []
    if progress:
        progress(cached, len(cells), 0)
    if todo:
        owned = executor is None
        ex = Executor(workers=workers, scheduler=scheduler) if owned else executor
        if owned:
            ex.__enter__()
        try:
            for done in ex.map(run_cell, todo, keys=[c.key for c in todo]):
                cell = todo[done.index]
                if done.error is not None:
                    failures.append({"key": cell.key, "robot": cell.robot, "setting": cell.setting.spec,
                                     "mode": cell.mode, "seed": cell.seed, "batch": cell.batch, "error": done.error})
                else:
                    path = write_cell(out, done.result)
                    computed += 1
                    if on_cell:
                        on_cell(cell, path)
                if progress:
                    progress(cached + computed + len(failures), len(cells), len(failures))
        except BaseException as exc:
            if owned:
                ex.__exit__(type(exc), exc, exc.__traceback__)
            _write_failures(out, failures)
            raise
        if owned:
            ex.__exit__(None, None, None)
    _write_failures(out, failures)
    results = write_results(out, study, cells)
    return SweepOutcome(cells=len(cells), computed=computed, cached=cached, failed=len(failures),
                        results=results, out=out, failures=tuple(failures), damaged=tuple(damaged))


def _write_failures(out: Path, failures: list[dict]) -> None:
    path = out / "failures.json"
    if failures:
        path.write_text(json.dumps(failures, indent=2) + "\n", encoding="utf-8")
    elif path.exists():
        path.unlink()
