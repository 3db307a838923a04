"""``dhkit sea-report``: the crane at sea with compensation off, tip and tip+winch."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

from dhkit_cli.common import console, errors_to_exit, fail, load, print_json


def register(app: typer.Typer) -> None:
    @app.command("sea-report")
    @errors_to_exit
    def sea_report_cmd(
        robot: Annotated[str, typer.Option("--robot", "-r", help="A shipped robot or robot file with a <mount>.")],
        hs: Annotated[float, typer.Option("--hs", help="Significant wave height \\[m].")] = 2.5,
        tp: Annotated[float, typer.Option("--tp", help="Peak period \\[s].")] = 9.0,
        gamma: Annotated[float, typer.Option("--gamma", help="JONSWAP peak factor, 1 to 10.")] = 3.3,
        heading: Annotated[
            float, typer.Option("--heading", help="Wave direction of travel vs the bow \\[deg] (180: head seas).")
        ] = 150.0,
        spread: Annotated[
            float | None,
            typer.Option("--spread", help="Short-crested seas: the cos-2s spreading exponent s (e.g. 4); "
                                          "default long-crested."),
        ] = None,
        duration: Annotated[float, typer.Option("--duration", help="Simulated time per run \\[s].")] = 300.0,
        seed: Annotated[int, typer.Option("--seed", help="Seed of the wave record (>= 0).")] = 1,
        dt: Annotated[float, typer.Option("--dt", help="Control tick \\[s].")] = 0.05,
        mode: Annotated[
            str, typer.Option("--mode", help="Controller mode: position (stick holds x_w) or velocity (released).")
        ] = "position",
        rao: Annotated[
            Path | None, typer.Option("--rao", help="Your vessel's RAO CSV (docs/reports.md), or 'box' for the "
                                                    "box-hull stand-in; default: the 90 m vessel's Capytaine table.")
        ] = None,
        mru_log: Annotated[
            Path | None, typer.Option("--mru-log", help="Replay a recorded MRU log CSV instead of a sea state.")
        ] = None,
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder; created if missing.")] = Path(
            "reports/sea"
        ),
        json_out: Annotated[
            bool, typer.Option("--json", help="Print summary.json's content instead of a table.")
        ] = False,
    ) -> None:
        """The crane at sea on the MuJoCo plant: compensation off, tip and tip+winch compared.

        No sockets; per run: efficiency per axis, saturation, limit violations, hook swing; CSV, JSON, PNG, HTML.
        """
        from dhkit.reports.sea import AXES, sea_report
        from dhkit.sea.spectrum import SeaState
        from dhkit.sea.vessel import box_hull_rao, read_mru_log, read_rao_csv

        if mode not in ("position", "velocity"):
            fail(f"--mode must be position or velocity, got '{mode}'")
        if seed < 0:
            fail(f"--seed must be >= 0, got {seed}")
        if not (math.isfinite(dt) and 0.005 <= dt <= 0.2):
            fail(f"--dt must be within 0.005 to 0.2 s, got {dt}")
        r = load(robot)
        sea = SeaState(hs, tp, gamma=gamma, heading=math.radians(heading), spreading=spread)
        table = None if rao is None else box_hull_rao() if str(rao) == "box" else read_rao_csv(rao)
        motion = read_mru_log(mru_log) if mru_log is not None else None
        summary = sea_report(r, sea, duration=duration, seed=seed, dt=dt, rao=table, motion=motion, out=out,
                             mode=mode)
        if json_out:
            print_json(summary)
            return
        crests = "" if sea.spreading is None else f" (spread s={sea.spreading:g})"
        t = Table(title=f"{r.name} at sea: Hs {hs:g} m, Tp {tp:g} s, heading {heading:g}°{crests}, seed {seed}, "
                        f"{duration:g} s, {mode} mode", box=box.SIMPLE)
        for col in ("compensation", *(f"eff {a}" for a in AXES), "saturation", "limit viol.", "max swing"):
            t.add_column(col, justify="right")
        for run in summary["runs"]:
            eff = run["efficiency"]
            t.add_row(run["compensation"], *(f"{100 * eff[a]:.1f} %" for a in AXES), f"{100 * run['saturation']:.1f} %",
                      str(run["limit_violations"]), f"{run['swing_max_deg']:.2f}°")
        console.print(t)
        console.print(f"files in {out}: summary.json, timeseries.csv, sea.png, report.html")
