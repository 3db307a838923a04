"""``dhkit sea-report``: the crane at sea with compensation off, tip and tip+winch."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

from dhkit.sea.mru import CLI_HELP as MRU_HELP
from dhkit_cli.commands.reports import progress_bar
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
        duration: Annotated[float, typer.Option(
            "--duration", help="Simulated time per run \\[s], more than 10 and at most 3600; the three runs take "
            "about as long again to compute (300 s: about 5 min on a 2-core machine).")] = 300.0,
        seed: Annotated[int, typer.Option("--seed", help="Seed of the wave record (>= 0).")] = 1,
        dt: Annotated[float, typer.Option("--dt", help="Control tick \\[s].")] = 0.05,
        mode: Annotated[
            str, typer.Option("--mode", help="Controller mode: position (stick holds x_w) or velocity (released).")
        ] = "position",
        rao: Annotated[
            Path | None, typer.Option("--rao", help="Your vessel's RAO CSV (docs/reports.md), or 'bem' for the "
                                                    "90 m vessel's Capytaine table; default: its box-hull model.")
        ] = None,
        mru_log: Annotated[
            Path | None, typer.Option("--mru-log", help="Replay a recorded MRU log CSV instead of a sea state.")
        ] = None,
        mru: Annotated[
            str | None, typer.Option("--mru", help=MRU_HELP)
        ] = None,
        sea_fmu: Annotated[
            str | None, typer.Option("--sea", help="A vessel FMU instead of the sea state: fmu=FILE.fmu[,map=DOF:NAME;"
                                     "...] (docs/fmi.md).")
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
        from dhkit.control.compensation import MODES
        from dhkit.reports.sea import MAX_DURATION, SETTLE, efficiency_text, sea_report
        from dhkit.sea.mru import MRUSpec
        from dhkit.sea.spectrum import SeaState
        from dhkit.sea.vessel import named_rao, read_mru_log

        if mode not in ("position", "velocity"):
            fail(f"--mode must be position or velocity, got '{mode}'")
        if seed < 0:
            fail(f"--seed must be >= 0, got {seed}")
        if not (math.isfinite(dt) and 0.005 <= dt <= 0.2):
            fail(f"--dt must be within 0.005 to 0.2 s, got {dt}")
        if not (math.isfinite(duration) and SETTLE < duration <= MAX_DURATION):
            fail(f"--duration must be more than {SETTLE:g} s (the settling time) and at most {MAX_DURATION:g} s per "
                 f"run, got {duration:g}")
        r = load(robot)
        sea = SeaState(hs, tp, gamma=gamma, heading=math.radians(heading), spreading=spread)
        table = None if rao is None else named_rao(rao)
        motion = read_mru_log(mru_log) if mru_log is not None else None
        spec = MRUSpec.parse(mru) if mru is not None else None
        if sea_fmu is not None:
            from dhkit.fmi.seafmu import motion_from_spec

            if mru_log is not None:
                fail("--sea fmu=... and --mru-log both give the vessel's motion: use one")
            motion = motion_from_spec(sea_fmu)
        try:
            with progress_bar("s simulated", terminal_only=True) as bar:  # on stderr: stdout carries the table/JSON
                tasks = {m: bar.add_task(f"{r.name} at sea · compensation {m}", total=round(duration))
                         for m in MODES}
                summary = sea_report(r, sea, duration=duration, seed=seed, dt=dt, rao=table, motion=motion, out=out,
                                     mode=mode, mru=spec,
                                     progress=lambda m, t: bar.update(tasks[m], completed=round(t)))
        finally:
            if hasattr(motion, "close"):  # a vessel FMU: its instance and unpacked files
                motion.close()
        if json_out:
            print_json(summary)
            return
        crests = "" if sea.spreading is None else f" (spread s={sea.spreading:g})"
        t = Table(title=f"{r.name} at sea: Hs {hs:g} m, Tp {tp:g} s, heading {heading:g}°{crests}, seed {seed}, "
                        f"{duration:g} s, {mode} mode", box=box.SIMPLE)
        axes, hook = summary["axes"], summary["hook"]
        for col in ("compensation", *(f"eff {a}" for a in axes), "saturation", "limit viol.") + (
                ("max swing",) if hook else ()):
            t.add_column(col, justify="right")
        for run in summary["runs"]:
            eff = run["efficiency"]
            t.add_row(run["compensation"], *(efficiency_text(eff[a]) for a in axes), f"{100 * run['saturation']:.1f} %",
                      str(run["limit_violations"]), *([f"{run['swing_max_deg']:.2f}°"] if hook else []))
        t.caption = (f"eff = 1 - std(compensated) / std(off), earth frame; n/a for off and where off moves less "
                     f"than {1000 * summary['efficiency_floor_m']:g} mm (std)")
        t.caption_justify = "left"
        console.print(t)
        for run in summary["runs"]:
            est, raw = run.get("estimator_error"), run.get("mru_error")
            if spec is not None and run["compensation"] == "tip+winch" and est and raw:
                bound = run.get("mru_bound_hook_z_m")
                console.print(f"MRU {summary['mru']['name']}: the compensator's heave error "
                              f"{1000 * est['heave_m']:.1f} mm "
                              f"(the MRU's latest sample {1000 * raw['heave_m']:.1f} mm); hook_z std "
                              f"{100 * run['std']['hook_z']:.2f} cm against {100 * (bound or 0):.2f} cm that its "
                              "in-band error alone forces")
        console.print(f"files in {out}: summary.json, timeseries.csv, sea.png, report.html")
