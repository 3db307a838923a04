"""``dhkit sway-report``: crane manoeuvres on the MuJoCo plant with each anti-sway method."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

from dhkit_cli.common import console, errors_to_exit, fail, load, print_json


def register(app: typer.Typer) -> None:
    @app.command("sway-report")
    @errors_to_exit
    def sway_report_cmd(
        robot: Annotated[str, typer.Option("--robot", "-r", help="A shipped robot or robot file with a hook.")],
        methods: Annotated[
            str, typer.Option("--methods", help="Comma-separated anti-sway methods: off, zv, zvd, ei, feedback.")
        ] = "off,zv,zvd,ei,feedback",
        manoeuvres: Annotated[
            str, typer.Option("--manoeuvres", help="Comma-separated: slew30, luff_out, figure8.")
        ] = "slew30,luff_out,figure8",
        ropes: Annotated[
            str, typer.Option("--ropes", help="Comma-separated: short (6 m), long (24 m).")
        ] = "short,long",
        dt: Annotated[float, typer.Option("--dt", help="Control tick \\[s].")] = 0.05,
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder; created if missing.")] = Path(
            "reports/sway"
        ),
        json_out: Annotated[
            bool, typer.Option("--json", help="Print summary.json's content instead of a table.")
        ] = False,
    ) -> None:
        """Anti-sway methods compared on the MuJoCo plant: slew 30 deg, luff out and a figure-8.

        Short and long rope, per method (shapers also tuned 20 % off): max/residual swing, move time; CSV, PNG, HTML.
        """
        from dhkit.control.shaping import METHODS
        from dhkit.reports.sway import MANOEUVRES, ROPES, sway_report

        def split(text: str, valid, what: str) -> tuple[str, ...]:
            items = tuple(x.strip() for x in text.split(",") if x.strip())
            bad = [x for x in items if x not in valid]
            if bad or not items:
                fail(f"--{what} '{text}': each must be one of {', '.join(valid)}")
            return items

        chosen = split(methods, METHODS, "methods")
        cases = split(manoeuvres, MANOEUVRES, "manoeuvres")
        lengths = split(ropes, tuple(ROPES), "ropes")
        if not (math.isfinite(dt) and 0.005 <= dt <= 0.2):
            fail(f"--dt must be within 0.005 to 0.2 s, got {dt}")
        r = load(robot)
        summary = sway_report(r, methods=chosen, manoeuvres=cases, ropes=lengths, dt=dt, out=out)
        if json_out:
            print_json(summary)
            return
        t = Table(title=f"{r.name}: anti-sway, tick {dt:g} s", box=box.SIMPLE)
        for col in ("method", "manoeuvre", "rope", "rope error", "max swing", "residual", "vs off", "move time",
                    "penalty"):
            t.add_column(col, justify="right")
        goals = {(g["method"], g["manoeuvre"], g["rope"], g["rope_error"]): g for g in summary["goals"]}
        for run in summary["runs"]:
            g = goals.get((run["method"], run["manoeuvre"], run["rope"], run["rope_error"]))
            vs = f"{-100 * g['residual_reduction']:+.0f} %" if g else ""
            pen = f"{g['move_time_penalty_periods']:+.2f} T" if g else ""
            t.add_row(run["method"], run["manoeuvre"], run["rope"], f"{run['rope_error']:+.0%}",
                      f"{run['max_swing_deg']:.2f}°", f"{run['residual_swing_deg']:.3f}°", vs,
                      f"{run['move_time']:.1f} s", pen)
        console.print(t)
        console.print(f"files in {out}: summary.json, runs.csv, timeseries.csv, sway.png, report.html")
