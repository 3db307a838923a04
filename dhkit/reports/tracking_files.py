"""A tracking run's files: ``tracking.csv``, ``summary.json``, the plots and ``report.html``."""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dhkit.reports.tracking import TrackingResult

def write_csv(result: TrackingResult, path: str | Path) -> Path:
    """``tracking.csv``: ``t``, desired ``x_d,y_d,z_d``, actual ``x,y,z``, ``error``, closest reachable
    ``x_r,y_r,z_r`` and ``excess``, solve time, hold flag, then actual and commanded joints (SI)."""
    path = Path(path)
    names = result.joint_names
    columns = [
        "t",
        "x_d",
        "y_d",
        "z_d",
        "x",
        "y",
        "z",
        "error",
        "x_r",
        "y_r",
        "z_r",
        "excess",
        "solve_time_s",
        "hold",
        *[f"q_{j}" for j in names],
        *[f"qdot_{j}" for j in names],
        *[f"qcmd_{j}" for j in names],
        *[f"qdotcmd_{j}" for j in names],
    ]
    err, excess = result.error, result.excess
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for k in range(result.t.size):
            writer.writerow(
                [
                    repr(float(v))
                    for v in (
                        result.t[k],
                        *result.desired[k],
                        *result.actual[k],
                        err[k],
                        *result.reachable_path[k],
                        excess[k],
                        result.solve_time_s[k],
                    )
                ]
                + [int(result.hold[k])]
                + [repr(float(v)) for v in (*result.q[k], *result.qdot[k], *result.q_cmd[k], *result.qdot_cmd[k])]
            )
    return path


def write_report(
    result: TrackingResult, out: str | Path, phase: Callable[[str], None] | None = None
) -> dict[str, Path]:
    """``tracking.csv``, ``summary.json``, the plots and a self-contained ``report.html`` in ``out``;
    ``phase(name)`` is called as each file is started."""
    from dhkit.reports import html, plots
    from dhkit.reports.grid_files import write_json

    def start(name: str) -> None:
        if phase:
            phase(name)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start("tracking.csv")
    files = {"csv": write_csv(result, out / "tracking.csv")}
    summary = result.summary()
    files["summary"] = write_json(out / "summary.json", summary)
    start("plots")
    files["xyz"] = plots.tracking_xyz(result, out / "tracking_xyz.png")
    files["path3d"] = plots.tracking_path_3d(result, out / "tracking_path.png")
    start("report.html")
    files["html"] = html.tracking_report(result, summary, [files["xyz"], files["path3d"]], out / "report.html")
    return files
