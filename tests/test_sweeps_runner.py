"""Studies on Dask: 1 worker, 2 workers and an external cluster give identical tables; a killed worker
loses and duplicates nothing; Ctrl-C then a rerun computes only the missing cells; a damaged cell file
is set aside and computed again."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dhkit.parallel import Executor
from dhkit.sweeps.cells import study_cells
from dhkit.sweeps.runner import run_cell, run_study, write_cell, write_results
from dhkit.sweeps.study import parse_study
from tests.procutil import interruptible

pytestmark = pytest.mark.slow

HANG_GUARD = 120  # [s] a hung engine fails the test instead of blocking the suite; not a speed test
# Budgets in generations (and a time limit no solve reaches): the rows cannot depend on the machine's load.
SMALL = """
robots = ["scara"]
modes = ["cold", "warm"]
seeds = [0]
batch = 5
[targets]
grid = 3
[[solvers]]
name = "ga"
population_size = [8, 16]
max_generations = 20
time_limit = 30.0
[[solvers]]
name = "dls"
max_iterations = 20
time_limit = 30.0
"""
# cells of a few tenths of a second, so that a worker is killed or a run interrupted mid-task
SLOWER = """
robots = ["youbot"]
seeds = [0, 1, 2, 3]
batch = 9
[targets]
grid = 3
[[solvers]]
name = "ga"
population_size = 64
max_generations = 80
target_cost = 0.0
time_limit = 30.0
"""
MACHINE_DEPENDENT = ["time_s"]


def _table(path: Path):
    import pyarrow.parquet as pq

    return pq.read_table(path).drop(MACHINE_DEPENDENT)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    (folder / "small.toml").write_text(SMALL, encoding="utf-8")
    study = parse_study(SMALL, folder / "small.toml")
    outcome = run_study(study, folder / "one", workers=1)
    assert outcome.computed == outcome.cells == 36 and outcome.failed == 0
    return study, outcome


def test_two_workers_give_the_table_of_one(small, tmp_path):
    study, one = small
    two = run_study(study, tmp_path / "two", workers=2)
    assert two.computed == two.cells and two.cached == 0
    assert _table(two.results).equals(_table(one.results))
    rows = _table(one.results)
    assert rows.num_rows == 3 * 27 * 2  # three settings, 27 targets, two modes
    assert set(rows.column("stop").to_pylist()) <= {"converged", "max_generations", "max_iterations", "stationary"}


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_an_external_scheduler_with_two_workers_gives_the_same_table(small, tmp_path):
    study, one = small
    dask = str(Path(sys.executable).with_name("dask"))
    info = tmp_path / "scheduler.json"
    common = ["--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
    procs = [_start([dask, "scheduler", "--port", "0", "--scheduler-file", str(info), *common])]
    try:
        deadline = time.monotonic() + HANG_GUARD
        while not info.is_file() and time.monotonic() < deadline:
            assert procs[0].poll() is None, procs[0].stderr.read().decode()
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:") and not address.endswith(":8786")
        for _ in range(2):
            procs.append(_start([dask, "worker", address, "--nthreads", "1", *common]))
        with Executor(scheduler=address) as ex:
            ex.client.wait_for_workers(2, timeout=HANG_GUARD)
            assert len(ex.worker_pids()) == 2
            outcome = run_study(study, tmp_path / "cluster", executor=ex)
        assert outcome.computed == outcome.cells
        assert _table(outcome.results).equals(_table(one.results))
    finally:
        _stop(procs)


def _in_this_process(study, out: Path) -> Path:
    """The study's results computed without Dask, one cell after the other (the reference)."""
    (out / "cells").mkdir(parents=True)
    cells = study_cells(study)
    for cell in cells:
        write_cell(out, run_cell(cell))
    return write_results(out, study, cells)


def test_a_killed_worker_loses_nothing_and_duplicates_nothing(tmp_path):
    study = parse_study(SLOWER, tmp_path / "slower.toml")
    reference = _in_this_process(study, tmp_path / "reference")
    killed: list[int] = []
    with Executor(workers=2) as ex:
        pids = ex.worker_pids()

        def kill_one(cell, path):
            if not killed:  # after the first cell: the other worker is mid-task, this one too
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])

        outcome = run_study(study, tmp_path / "killed", executor=ex, on_cell=kill_one)
        assert pids[0] not in ex.worker_pids()  # the engine replaced the killed worker
    assert killed and outcome.failed == 0
    assert outcome.computed == outcome.cells == len(study_cells(study)) == 12
    keys = _table(outcome.results).column("key").to_pylist()
    assert sorted(set(keys)) == sorted(c.key for c in study_cells(study)) and len(keys) == 12 * 9  # each cell once
    assert _table(outcome.results).equals(_table(reference))


def _sweep(args: list[str], cwd: Path) -> list[str]:
    return [sys.executable, "-m", "dhkit_cli.main", "sweep", *args]


def test_ctrl_c_then_rerun_computes_only_the_missing_cells(tmp_path):
    (tmp_path / "slower.toml").write_text(SLOWER, encoding="utf-8")
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(_sweep(["slower.toml", "--out", str(out), "--workers", "2"], tmp_path), cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=interruptible)
    try:
        deadline = time.monotonic() + HANG_GUARD
        while len(list((out / "cells").glob("*.parquet"))) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()[1].decode()
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=HANG_GUARD)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err.decode()
    assert "cells are stored in" in err.decode() and "rerun the same command to resume" in err.decode()
    stored = {p.stem for p in (out / "cells").glob("*.parquet")}
    assert 2 <= len(stored) < 12  # interrupted mid-study, whole cells only
    assert not list((out / "cells").glob(".*tmp"))  # no half-written cell
    rerun = subprocess.run(_sweep(["slower.toml", "--out", str(out), "--json"], tmp_path), cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=HANG_GUARD)
    assert rerun.returncode == 0, rerun.stderr
    result = json.loads(rerun.stdout)
    assert result["cells"] == 12 and result["cached"] == len(stored) and result["computed"] == 12 - len(stored)
    assert result["failed"] == 0 and Path(result["results"]).is_file()
    assert (out / "report.html").is_file()


def test_a_truncated_or_emptied_cell_is_computed_again_and_said(small, tmp_path):
    study, one = small
    out = tmp_path / "damaged"
    shutil.copytree(one.out, out)
    cells = sorted((out / "cells").glob("*.parquet"))
    truncated, emptied = cells[3], cells[7]
    truncated.write_bytes(truncated.read_bytes()[: truncated.stat().st_size // 2])
    emptied.write_bytes(b"")
    (study.path.parent / "small.toml").write_text(SMALL, encoding="utf-8")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    run = subprocess.run(_sweep([str(study.path), "--out", str(out), "--workers", "1", "--json"], tmp_path),
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=HANG_GUARD)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["computed"] == 2 and result["cached"] == 34 and result["failed"] == 0
    damaged = {d["key"]: d["error"] for d in result["damaged"]}
    assert set(damaged) == {truncated.stem, emptied.stem}
    assert "Parquet file size is 0 bytes" in damaged[emptied.stem]
    for path in (truncated, emptied):
        assert f"{path.stem}.parquet could not be read" in run.stderr
        assert path.with_suffix(".damaged").is_file()  # kept for a look, never read
    assert _table(out / "results.parquet").equals(_table(one.results))  # the same rows as before the damage
    again = run_study(study, out, workers=1)  # every cell stored and sound: no engine, nothing computed
    assert again.damaged == () and again.computed == 0 and again.cached == 36


ZONED = """
robots = ["zoned.xml"]
[targets]
csv = "targets.csv"
[[solvers]]
name = "dls"
max_iterations = 60
time_limit = 30.0
"""
SCARA = Path(__file__).resolve().parents[1] / "robots" / "scara.xml"
TARGET_MM = (450.0, 200.0, 300.0)  # a point the SCARA reaches, in the file's unit [mm]


def _zoned(folder: Path, xyz_mm) -> None:
    zone = f'  <keepout name="post" type="box" xyz="{xyz_mm[0]} {xyz_mm[1]} {xyz_mm[2]}" size="80 80 80"/>\n'
    (folder / "zoned.xml").write_text(SCARA.read_text(encoding="utf-8").replace("</robot>", zone + "</robot>"),
                                      encoding="utf-8")


def test_editing_a_robots_zone_recomputes_its_cells_on_the_same_workers(tmp_path):
    # The cell key is the robot's whole key (dhkit.model.fingerprint.robot_key), zones included, and a
    # worker keys its loaded robot by it: a moved zone is another robot, never a stale cached cell.
    import pyarrow.parquet as pq

    from dhkit import load_robot
    from dhkit.model.fingerprint import fingerprint
    from dhkit.sweeps.study import load_study

    (tmp_path / "s.toml").write_text(ZONED, encoding="utf-8")
    (tmp_path / "targets.csv").write_text("x,y,z\n" + ",".join(f"{v / 1000:g}" for v in TARGET_MM) + "\n")
    _zoned(tmp_path, (-400.0, 0.0, 100.0))  # far from the target
    out = tmp_path / "out"
    with Executor(workers=1) as ex:  # one worker process for all three runs: its cache lives on
        first = run_study(load_study(tmp_path / "s.toml"), out, executor=ex)
        before = pq.read_table(first.results).to_pylist()  # results.parquet is rebuilt by every run
        again = run_study(load_study(tmp_path / "s.toml"), out, executor=ex)
        _zoned(tmp_path, TARGET_MM)  # the zone moved onto the target
        moved = run_study(load_study(tmp_path / "s.toml"), out, executor=ex)
    assert (first.computed, again.computed, again.cached) == (1, 0, 1)  # an unchanged robot: reused
    assert (moved.computed, moved.cached, moved.failed) == (1, 0, 0)
    (row,) = pq.read_table(moved.results).to_pylist()
    assert len(list((out / "cells").glob("*.parquet"))) == 2 and row["key"] != before[0]["key"]
    assert row["fingerprint"] == fingerprint(load_robot(str(tmp_path / "zoned.xml")).spec)
    assert before[0]["error"] < 1e-6 and before[0]["success"]
    assert row["error"] > 0.02 and not row["success"]  # solved with the moved zone, not the cached robot
