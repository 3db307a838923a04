"""``dhkit fmu`` (an FMI 2.0 co-simulation FMU of the plant, controller, vessel or scripted input) and
``dhkit cosim`` (an OSP case run in libcosim or FMPy, reported as ``sea-report`` does)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from dhkit_cli.common import console, err_console, errors_to_exit, fail, load, print_json


def register(app: typer.Typer) -> None:
    @app.command("fmu")
    @errors_to_exit
    def fmu_cmd(
        robot: Annotated[str | None, typer.Argument(help="A shipped robot or robot file (plant, controller).")] = None,
        part: Annotated[str, typer.Option("--part", help="plant, controller, vessel or input.")] = "plant",
        out: Annotated[Path | None, typer.Option("--out", "-o", help="The FMU file to write (.fmu).")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="Print the FMU's variables as JSON.")] = False,
    ) -> None:
        """Write an FMI 2.0 co-simulation FMU (pythonfmu) of dhkit's plant, controller, vessel or input.

        The FMU runs dhkit's own Python code: the machine that runs it needs a Python with dhkit installed.
        """
        from dhkit.fmi.build import PARTS, build_fmu
        from dhkit.fmi.fmpy_run import validation_problems

        if part not in PARTS:
            fail(f"--part '{part}' is not one of {', '.join(PARTS)}")
        if part in ("plant", "controller") and robot is None:
            fail(f"--part {part} needs a ROBOT (a shipped name or a robot file)")
        r = load(robot) if robot is not None else None
        out = out or Path(f"{part}.fmu")
        built = build_fmu(part, out, r)
        problems = validation_problems(built.path)
        if problems:
            fail(f"{built.path}: FMPy's validation: {problems[0]}")
        if as_json:
            print_json({"path": str(built.path), "part": part, "robot": built.robot,
                        "model_identifier": built.model_identifier, "validation_problems": problems,
                        "variables": [{"name": v.name, "type": v.kind, "causality": v.causality,
                                       "variability": v.variability, "unit": v.unit, "start": v.start,
                                       "description": v.description} for v in built.variables]})
            return
        counts = {c: sum(v.causality == c for v in built.variables) for c in ("input", "output", "parameter")}
        console.print(f"wrote {built.path}: {built.model_identifier}, {counts['input']} inputs, "
                      f"{counts['output']} outputs, {counts['parameter']} parameters; FMPy validation: no problem")

    @app.command("cosim")
    @errors_to_exit
    def cosim_cmd(
        case: Annotated[Path, typer.Argument(help="An OSP case folder (OspSystemStructure.xml) or the file.")],
        robot: Annotated[str, typer.Option("--robot", "-r", help="The robot of the case's plant and controller.")
                         ] = "knuckle",
        duration: Annotated[float, typer.Option("--duration", help="Simulated time per run \\[s].")] = 120.0,
        engine: Annotated[str, typer.Option("--engine", help="libcosim (OSP's engine) or fmpy.")] = "libcosim",
        build: Annotated[bool, typer.Option("--build/--no-build", help="Build the case's missing FMUs first.")
                         ] = True,
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder; created if missing.")] = Path(
            "reports/cosim"),
        as_json: Annotated[bool, typer.Option("--json", help="Print summary.json's content.")] = False,
    ) -> None:
        """Run an OSP case (vessel -> plant <-> controller <- input) with compensation off and as the case says.

        Writes the observer's CSV files (libcosim) and sea-report's summary.json, timeseries.csv, sea.png, report.html.
        """
        import math

        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        from dhkit.fmi.cosim import cosim_report, read_case
        from dhkit.fmi.osp import build_case_fmus

        if not (math.isfinite(duration) and duration > 0):
            fail(f"--duration must be > 0 s, got {duration}")
        r = load(robot)
        folder = case if case.is_dir() else case.parent
        read_case(case)
        if build:
            build_case_fmus(folder, r)
        with Progress(TextColumn("co-simulation"), BarColumn(), TextColumn("{task.percentage:>3.0f} %"),
                      TimeRemainingColumn(), console=err_console, transient=True, disable=as_json) as bar:
            task = bar.add_task("cosim", total=1.0)
            summary = cosim_report(r, case, duration=duration, engine=engine, out=out,
                                   progress=lambda k, n: bar.update(task, completed=k / n))
        if as_json:
            print_json(summary)
            return
        from dhkit.reports.sea import efficiency_text

        for run in summary["runs"]:
            eff = run["efficiency"]
            swing = "" if run["swing_max_deg"] is None else f", max swing {run['swing_max_deg']:.2f}°"
            console.print(f"{run['compensation']:>10}: "
                          + ", ".join(f"eff {a} {efficiency_text(eff.get(a))}" for a in summary["axes"])
                          + f", limit violations {run['limit_violations']}{swing}")
        console.print(f"files in {out}: summary.json, timeseries.csv, sea.png, report.html"
                      + (", observer-*/ (libcosim's CSV)" if engine == "libcosim" else ""))
