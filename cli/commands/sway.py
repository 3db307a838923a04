"""``dhkit sway-report``: crane manoeuvres on the MuJoCo plant with each anti-sway method."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

from dhkit_cli.commands.reports import progress_bar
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
            str | None, typer.Option("--manoeuvres", help="Comma-separated: slew30, luff_out, figure8 (default: all; "
                                     "with --quick: slew30).")
        ] = None,
        ropes: Annotated[
            str | None, typer.Option("--ropes", help="Comma-separated: short (6 m), long (24 m) (default: both; with "
                                     "--quick: short).")
        ] = None,
        quick: Annotated[bool, typer.Option(
            "--quick", help="5 runs instead of 78: slew30 on the short rope, each method at its nominal tuning only "
            "(about 1-2 min on a 2-core machine).")] = False,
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
        The full report is 78 simulated runs, about 15-20 min on a 2-core machine; --quick takes 1-2 min.
        """
        from dhkit.control.shaping import METHODS
        from dhkit.reports.sway import MANOEUVRES, ROPE_ERRORS, ROPES, plan, sway_report

        def split(text: str, valid, what: str) -> tuple[str, ...]:
            items = tuple(x.strip() for x in text.split(",") if x.strip())
            bad = [x for x in items if x not in valid]
            if bad or not items:
                fail(f"--{what} '{text}': each must be one of {', '.join(valid)}")
            return items

        chosen = split(methods, METHODS, "methods")
        cases = split(manoeuvres or ("slew30" if quick else ",".join(MANOEUVRES)), MANOEUVRES, "manoeuvres")
        lengths = split(ropes or ("short" if quick else ",".join(ROPES)), tuple(ROPES), "ropes")
        errors = (0.0,) if quick else ROPE_ERRORS
        if not (math.isfinite(dt) and 0.005 <= dt <= 0.2):
            fail(f"--dt must be within 0.005 to 0.2 s, got {dt}")
        r = load(robot)
        total = len(list(plan(chosen, cases, lengths, errors)))
        with progress_bar("runs", terminal_only=True) as bar:  # on stderr: stdout carries the table or the JSON
            task = bar.add_task(f"{r.name} · anti-sway", total=total)
            summary = sway_report(r, methods=chosen, manoeuvres=cases, ropes=lengths, dt=dt, out=out,
                                  rope_errors=errors, progress=lambda done, _total: bar.update(task, completed=done))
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
