"""A grid run's files: ``targets.csv``, ``summary.json``, the plots, ``report.html`` and the comparison."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from dhkit.jsonable import jsonable
from dhkit.reports.grid import GridResult


def write_csv(result: GridResult, path: str | Path) -> Path:
    """``targets.csv``: ``x,y,z``, ``q_<joint>`` (SI), ``error,best,time_s,reachable``, then extras."""
    path = Path(path)
    rows = result.rows()
    columns = [
        "x",
        "y",
        "z",
        *[f"q_{name}" for name in result.joint_names],
        "error",
        "best",
        "time_s",
        "reachable",
        "excess",
        "success",
        "iterations",
        "reason",
        "index",
    ]
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in row.items()})
    return path


def read_csv(path: str | Path) -> list[dict[str, str]]:
    with Path(path).open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_report(result: GridResult, out: str | Path, *, extra: dict[str, Any] | None = None) -> dict[str, Path]:
    """All outputs of one grid run in ``out``: CSV, summary JSON, PNGs and a self-contained HTML."""
    from dhkit.reports import html, plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"csv": write_csv(result, out / "targets.csv")}
    summary = result.summary()
    if extra:
        summary.update(extra)
    files["summary"] = write_json(out / "summary.json", summary)
    files["scatter"] = plots.grid_error_scatter(result, out / "error_scatter.png")
    files["excess"] = plots.grid_excess_histogram(result, out / "excess_hist.png")
    files["times"] = plots.grid_time_distribution(result, out / "solve_times.png")
    files["html"] = html.grid_report(
        result, summary, [files["scatter"], files["excess"], files["times"]], out / "report.html"
    )
    return files


def write_comparison(results: list[GridResult], out: str | Path) -> dict[str, Path]:
    """``comparison.json``, a comparison PNG and ``report.html`` across robots and solvers."""
    from dhkit.reports import html, plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [comparison_row(r) for r in results]
    files = {"summary": write_json(out / "comparison.json", rows)}
    files["plot"] = plots.grid_comparison(results, out / "comparison.png")
    files["html"] = html.comparison_report(results, rows, files["plot"], out / "report.html")
    return files


def comparison_row(result: GridResult) -> dict[str, Any]:
    """The comparison table's row for one run (SI units)."""
    s = result.summary()
    return {
        "robot": result.robot,
        "solver": result.solver,
        "spec": result.spec,
        "warm": result.warm,
        "targets": s["targets"],
        "reachable": s["reachable"],
        "within_1mm_of_best": s["within_1mm_of_best"],
        "success": s["success"],
        "limit_violations": s["limit_violations"],
        "time_limit_hits": s["time_limit_hits"],
        "excess_p95_m": s["excess_m"]["p95"],
        "excess_max_m": s["excess_m"]["max"],
        "error_median_m": s["error_m"]["median"],
        "time_median_s": s["time_s"]["median"],
        "time_p95_s": s["time_s"]["p95"],
        "settings": result.settings_text(),
    }


def write_json(path: Path, obj) -> Path:
    """``obj`` as indented JSON (SI values, :func:`dhkit.jsonable.jsonable`) at ``path``, atomically."""
    tmp = path.with_suffix(path.suffix + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(jsonable(obj), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path
