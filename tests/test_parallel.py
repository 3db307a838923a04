"""The shared executor: grid-report --jobs and bench --jobs run on it, Ctrl-C stops them at once,
bench checks its output path before working."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dhkit.parallel import Executor, ExecutorError, run_parallel
from dhkit.reports.bench import run_benchmark
from dhkit_cli.main import app
from tests.procutil import children, interruptible

HANG_GUARD = 120  # [s]
# Ctrl-C must stop a parallel grid report "within a second" (issue 15; it took ~12 s). On this shared,
# loaded machine the bound is generous; it still fails the old behaviour.
STOP_BOUND = 5.0  # [s]


def test_run_parallel_keeps_the_order_and_map_reports_errors():
    # functions the workers can import (a test module's own would not be on their path)
    assert run_parallel(math.sqrt, [9, 1, 4], jobs=1) == [3, 1, 2]
    with Executor(workers=2) as ex:
        done = sorted(ex.map(math.sqrt, [0, 1, 4, 9, -1, 25]), key=lambda d: d.index)
    assert [d.result for d in done] == [0, 1, 2, 3, None, 5]
    assert done[4].error == "ValueError: math domain error"  # one failed task, the others go on


def test_bad_executor_arguments_are_one_clear_error():
    with pytest.raises(ExecutorError, match="workers must be an integer >= 1"):
        Executor(workers=0)
    with pytest.raises(ExecutorError, match="tcp://127.0.0.1:8786"):
        Executor(scheduler="localhost")


def test_bench_jobs_2_gives_the_rows_of_jobs_1():
    kwargs = dict(peers=(), modes=("cold", "warm"), grid=2, time_limit=30.0)
    one = run_benchmark(["scara"], ["dls:max_iterations=30", "ga:max_generations=10"], jobs=1, **kwargs)
    two = run_benchmark(["scara"], ["dls:max_iterations=30", "ga:max_generations=10"], jobs=2, **kwargs)
    strip = ("median_time_s", "p95_time_s")
    assert [{k: v for k, v in r.to_json().items() if k not in strip} for r in two] == [
        {k: v for k, v in r.to_json().items() if k not in strip} for r in one
    ]
    assert [(r.solver, r.mode) for r in one] == [("dls:max_iterations=30", "cold"), ("dls:max_iterations=30", "warm"),
                                                  ("ga:max_generations=10", "cold"), ("ga:max_generations=10", "warm")]


def test_bench_checks_its_json_path_before_benchmarking(monkeypatch, tmp_path):
    import dhkit.reports.bench as bench

    def never(*args, **kwargs):
        raise AssertionError("the benchmark ran before the output path was checked")

    monkeypatch.setattr(bench, "run_benchmark", never)
    runner = CliRunner()
    result = runner.invoke(app, ["bench", "--quick", "--no-peers", "--json", "/nonexistent/d/b.json"])
    assert result.exit_code == 1
    assert "--json /nonexistent/d/b.json: the folder /nonexistent/d does not exist" in " ".join(result.output.split())
    result = runner.invoke(app, ["bench", "--quick", "--json", str(tmp_path)])
    assert result.exit_code == 1 and "is a folder" in result.output


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_grid_report_jobs_2_stops_at_once_on_ctrl_c(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    args = [sys.executable, "-m", "dhkit_cli.main", "grid-report", "-r", "youbot", "-s", "ga", "--n", "8",
            "--jobs", "2", "--out", str(tmp_path / "grid")]
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=interruptible)
    try:
        deadline = time.monotonic() + HANG_GUARD
        workers: set[int] = set()
        while len(workers) < 2 and time.monotonic() < deadline:  # the two Dask workers (and a resource tracker)
            assert proc.poll() is None, proc.communicate()[1].decode()
            workers = children(proc.pid)
            time.sleep(0.1)
        time.sleep(3.0)  # the workers import dhkit and start solving
        assert proc.poll() is None
        start = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=HANG_GUARD)
        stopped = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err.decode()
    assert stopped < STOP_BOUND, f"took {stopped:.1f} s to stop after Ctrl-C"
    time.sleep(0.5)
    alive = [pid for pid in workers if Path(f"/proc/{pid}").exists() and "zombie" not in _state(pid)]
    assert not alive, f"worker processes left behind: {alive}"


def _state(pid: int) -> str:
    try:
        return (Path(f"/proc/{pid}/status").read_text().split("State:")[1].split("\n")[0]).lower()
    except (OSError, IndexError):
        return "zombie"


def _dhkit_imports(path: Path) -> set[str]:
    import ast

    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return {n for n in names if n.startswith("dhkit")}


def test_reports_and_sweeps_do_not_import_each_other_in_a_cycle():
    # sweeps sit above reports (a study reuses the grid's limits and the bench's solver specs); the executor
    # both need lives below them in dhkit.parallel, which imports neither (lazy imports in functions count)
    root = Path(__file__).resolve().parents[1] / "dhkit"
    upward = {f"reports/{p.name}": sorted(n for n in _dhkit_imports(p) if n.startswith("dhkit.sweeps"))
              for p in sorted((root / "reports").glob("*.py"))}
    assert {k: v for k, v in upward.items() if v} == {}
    assert not {n for n in _dhkit_imports(root / "parallel.py") if n.startswith(("dhkit.reports", "dhkit.sweeps"))}
