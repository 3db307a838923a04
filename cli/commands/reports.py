"""``dhkit grid-report`` and ``dhkit track-report``: the paper's Fig. 5 and Fig. 4b for any robot and solver."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from dhkit.reports.grid import GRID_MAX, GRID_MIN  # in the help texts (numpy only: cheap to import)
from dhkit.reports.tracking import MAX_STEPS
from dhkit.solvers import DEFAULT_SOLVER  # the one default of every command
from dhkit_cli.commands.serve import WeightsOpt
from dhkit_cli.common import console, err_console, errors_to_exit, fail, load, print_json, print_table

SolverOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--solver",
        "-s",
        help="Solver, optionally with parameters: NAME or NAME:KEY=VALUE,KEY=VALUE (e.g. "
        "ga:max_generations=50); names: memetic (the default), dls, ga, placo, placo-best, or a plug-in's; repeat "
        "to compare several.",
    ),
]
ParamOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--param",
        "-p",
        help="Alias: a solver parameter KEY=VALUE for every --solver (same as NAME:KEY=VALUE); repeatable.",
    ),
]
TimeLimitOpt = Annotated[
    float | None,
    typer.Option("--time-limit", help="The solver's time limit per solve \\[s] (default: the solver's own)."),
]
ToleranceOpt = Annotated[
    float | None, typer.Option("--tolerance", help="The solver's success tolerance \\[m] (default 1e-3).")
]
OutOpt = Annotated[
    Path, typer.Option("--out", "-o", help="Output folder (CSV, JSON, PNGs, report.html); created if missing.")
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the summary as JSON (SI units) instead of a table.")]


def _solver_params(spec: str, params, time_limit, tolerance, weights=None) -> tuple[str, dict[str, Any]]:
    """``--solver NAME:K=V,...`` plus ``--param``, ``--time-limit``, ``--tolerance``, ``--weights`` ->
    ``(name, params)``."""
    from dhkit.solvers.spec import spec_with_params, weights_params

    name, out = spec_with_params(spec, params)
    out.update(weights_params(weights))
    if time_limit is not None:
        out["time_limit"] = time_limit
    if tolerance is not None:
        out["tolerance"] = tolerance
    return name, out


def _check_out(out: Path, subfolders: list[str] = ()) -> None:
    """The output folder (and run sub-folders) must be folders or creatable: checked before any work."""
    for folder in [out, *(out / name for name in subfolders)]:
        if folder.exists() and not folder.is_dir():
            fail(f"--out: {folder} is a file, not a folder; give a folder (it is created if missing)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"--out: cannot create the folder {out}: {exc.strerror or exc}")


def progress_bar(unit: str, terminal_only: bool = False) -> Progress:
    # on stderr: stdout carries the results (a table, or JSON for scripts); ``terminal_only``: nothing
    # at all when stderr is a file or a pipe (no final bar in a log)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(unit),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
        disable=terminal_only and not err_console.is_terminal,
    )


def _track_progress() -> Progress:
    # the ticks, then one line per phase after the loop (reference points, lag, files), on stderr
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
    )


def _len(value) -> str:
    from dhkit.reports.units import length_text

    return length_text(value)


def _dur(value) -> str:
    from dhkit.reports.units import duration_text

    return duration_text(value)


def _grid_table(rows: list[dict[str, Any]]) -> Table:
    table = Table(
        title="Grid report: solver error against the best achievable",
        title_justify="left",
        box=box.SIMPLE_HEAD,
        padding=(0, 1),
        collapse_padding=True,
        pad_edge=False,
    )
    table.caption = (
        "N: targets; reach: reachable; ≤1mm: within 1 mm of the best achievable; ok: success "
        "claimed; viol: joint-limit violations; t-lim: stopped by the time limit; exc95/excmax: "
        "p95/max excess error over the best achievable; t50/t95: median/p95 solve time"
    )
    table.caption_justify = "left"
    for col in ("robot", "solver", "N", "reach", "≤1mm", "ok", "viol", "t-lim", "exc95", "excmax", "t50", "t95"):
        table.add_column(col, justify="left" if col in ("robot", "solver") else "right", no_wrap=True)
    for r in rows:
        ok = r["within_1mm_of_best"] == r["targets"]
        table.add_row(
            r["robot"],
            escape(r.get("spec", r["solver"])) + (" (warm)" if r["warm"] else ""),
            str(r["targets"]),
            str(r["reachable"]),
            f"[{'green' if ok else 'yellow'}]{r['within_1mm_of_best']}[/]",
            str(r["success"]),
            f"[{'green' if r['limit_violations'] == 0 else 'red'}]{r['limit_violations']}[/]",
            str(r["time_limit_hits"]),
            _len(r["excess_p95_m"]),
            _len(r["excess_max_m"]),
            _dur(r["time_median_s"]),
            _dur(r["time_p95_s"]),
        )
    return table


def _show_in_meshcat(robot, result) -> None:
    """The error cloud in the Meshcat view beside the robot, until Ctrl-C.

    The viewer's ``open_view`` with a point cloud added here. Any problem with the (optional) viewer is
    reported in one line and never fails the report.
    """
    import time

    from dhkit.reports.plots import error_colours

    try:
        import meshcat.geometry as g

        from dhkit.viz.view_client import open_view

        with open_view(robot) as view:
            colours = error_colours(result.error).T.astype("float32")
            size = 0.012 * float(robot.workspace.scale)
            view.scene.vis[view.scene.path("error_cloud")].set_object(
                g.PointCloud(result.targets.T.astype("float32"), colours, size=size)
            )
            console.print(
                f"error cloud of {result.label} in Meshcat: [bold]{view.web_url}[/] "
                "(colour = error, as in error_scatter.png); Ctrl-C to go on",
                highlight=False,
            )
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
    except Exception as exc:  # the viewer is optional: a report never fails because of it
        console.print(f"[yellow]--view skipped:[/] the Meshcat view is not available ({exc})")


def register(app: typer.Typer) -> None:
    @app.command("grid-report")
    @errors_to_exit
    def grid_report_cmd(
        robot: Annotated[
            list[str], typer.Option("--robot", "-r", help="A shipped robot, a robot XML file, or 'all'; repeatable.")
        ],
        solver: SolverOpt = None,
        n: Annotated[
            int,
            typer.Option(
                "--n", help=f"Targets per axis, {GRID_MIN} to {GRID_MAX}: n^3 equally spaced targets, corners included."
            ),
        ] = 8,
        seed: Annotated[
            int, typer.Option("--seed", help="Seed, >= 0: each target's solver RNG is drawn from (seed, target index).")
        ] = 0,
        jobs: Annotated[
            int, typer.Option("--jobs", "-j", help="Processes (cold start only); results equal a 1-process run.")
        ] = 1,
        out: OutOpt = Path("reports/grid"),
        warm: Annotated[
            bool,
            typer.Option(
                "--warm",
                help="Warm start: visit the targets in snake order, each solve starting from the last (one process).",
            ),
        ] = False,
        params: ParamOpt = None,
        time_limit: TimeLimitOpt = None,
        tolerance: ToleranceOpt = None,
        weights: WeightsOpt = None,
        view: Annotated[
            bool, typer.Option("--view", help="Also show the error cloud in the Meshcat view (if available).")
        ] = False,
        json_out: JsonOpt = False,
    ) -> None:
        """Solve n^3 targets filling the workspace box; compare with the best achievable (the paper's Fig. 5).

        Writes targets.csv, summary.json, PNG plots and a self-contained report.html to OUT; with several
        robots or solvers, one sub-folder per run and a comparison report.html.
        """
        from dhkit import shipped_robots
        from dhkit.reports.grid import check_grid_size, solve_grid
        from dhkit.reports.grid_files import comparison_row, write_comparison, write_report
        from dhkit.reports.html import folder_name, run_folder
        from dhkit.reports.reference import reference
        from dhkit.solvers import make_solver

        # every option, robot and solver parameter is checked before the first target is solved
        check_grid_size(n)
        if seed < 0:
            fail(f"--seed must be an integer >= 0; got {seed}")
        if jobs < 1:
            fail(f"--jobs must be >= 1; got {jobs}")
        if warm and jobs > 1:
            fail("--warm follows the snake path in one process: drop --jobs or use --jobs 1")
        names = [name for r in robot for name in (shipped_robots() if r == "all" else [r])]
        robots = [load(name) for name in dict.fromkeys(names)]
        specs = [_solver_params(spec, params, time_limit, tolerance, weights)
                 for spec in dict.fromkeys(solver or [DEFAULT_SOLVER])]
        folders = []
        for r in robots:
            for name, kwargs in specs:
                label = make_solver(name, r, seed=seed, **kwargs).name  # unknown names, bad values: now
                folders.append(folder_name(r.name, label, kwargs, warm))
        several = len(robots) * len(specs) > 1
        _check_out(out, folders if several else [])
        results, files = [], []
        with progress_bar("targets") as progress:
            for r in robots:
                targets = r.workspace.grid(n)
                ref_task = progress.add_task(f"{r.name}: best achievable (cached)", total=None)
                ref = reference(r, targets)
                progress.update(ref_task, total=targets.shape[0], completed=targets.shape[0])
                for name, kwargs in specs:
                    task = progress.add_task(f"{r.name} · {name}", total=targets.shape[0])
                    result = solve_grid(
                        r,
                        name,
                        n=n,
                        seed=seed,
                        jobs=jobs,
                        warm=warm,
                        params=kwargs,
                        reference=ref,
                        progress=lambda k, t=task: progress.advance(t, k),
                    )
                    folder = out / run_folder(result) if several else out
                    files.append(write_report(result, folder, extra={"jobs": jobs}))
                    results.append(result)
        rows = [comparison_row(res) for res in results]
        comparison = write_comparison(results, out) if several else None
        if json_out:
            print_json(
                {
                    "runs": [
                        dict(res.summary(), files={k: str(v) for k, v in f.items()})
                        for res, f in zip(results, files, strict=True)
                    ],
                    "comparison": {k: str(v) for k, v in comparison.items()} if comparison else None,
                }
            )
            return
        print_table(_grid_table(rows))
        report = comparison["html"] if comparison else files[0]["html"]
        console.print(f"report: [bold]{escape(str(report))}[/] (CSV, JSON and PNGs beside it)", highlight=False)
        if view:
            by_name = {r.name: r for r in robots}
            for res in results:
                _show_in_meshcat(by_name[res.robot], res)

    @app.command("track-report")
    @errors_to_exit
    def track_report_cmd(
        robot: Annotated[str, typer.Option("--robot", "-r", help="A shipped robot or a robot XML file.")],
        path: Annotated[
            str,
            typer.Option(
                "--path", help="circle, line, figure8, or a CSV file (UTF-8; t, x, y, z columns in \\[-1, 1])."
            ),
        ] = "circle",
        mode: Annotated[
            str, typer.Option("--mode", help="position (stick = tool position) or velocity (stick = tool velocity).")
        ] = "position",
        solver: Annotated[
            str,
            typer.Option(
                "--solver", "-s", help="Solver, optionally with parameters: NAME or NAME:KEY=VALUE,KEY=VALUE."
            ),
        ] = DEFAULT_SOLVER,
        rate: Annotated[float, typer.Option("--rate", help="Control rate \\[Hz].")] = 50.0,
        duration: Annotated[
            float | None,
            typer.Option(
                "--duration",
                help=f"Length of the run \\[s] (default: one period, or the CSV's length); duration x rate at most "
                f"{MAX_STEPS} ticks.",
            ),
        ] = None,
        period: Annotated[
            float | None,
            typer.Option(
                "--period",
                help="Period of the scripted path \\[s] (default: slow enough for the joints, at least 8 s).",
            ),
        ] = None,
        radius: Annotated[
            float | None,
            typer.Option(
                "--radius",
                help="Size of the scripted path in input units (0, 1] (default: the largest of 0.5, 0.4, ... 0.05 "
                "whose whole path is reachable).",
                show_default=False,
            ),
        ] = None,
        lag: Annotated[
            float | None, typer.Option("--lag", help="First-order lag of the simulated joints \\[s] (default: none).")
        ] = None,
        seed: Annotated[int, typer.Option("--seed", help="Solver seed, >= 0.")] = 0,
        params: ParamOpt = None,
        time_limit: TimeLimitOpt = None,
        tolerance: ToleranceOpt = None,
        weights: WeightsOpt = None,
        out: OutOpt = Path("reports/track"),
        json_out: JsonOpt = False,
        anti_sway: Annotated[
            str, typer.Option("--anti-sway", help="Input shaping of the command: off, zv, zvd or ei (hooked robots).")
        ] = "off",
    ) -> None:
        """Track a scripted input through the live control loop; desired vs actual X, Y, Z (the paper's Fig. 4b)."""
        from dhkit.control.shaping import anti_sway_for
        from dhkit.reports.tracking import plan_tracking, run_tracking
        from dhkit.reports.tracking_files import write_report

        if seed < 0:
            fail(f"--seed must be an integer >= 0; got {seed}")
        r = load(robot)
        if anti_sway == "feedback":
            fail("--anti-sway feedback needs a measured hook swing; track-report's simulated joints have none "
                 "(dhkit sway-report runs it on the plant)")
        anti_sway_for(r, anti_sway)  # a clear error for a bad name or a robot without hook
        name, solver_params = _solver_params(solver, params, time_limit, tolerance, weights)
        _check_out(out)
        plan = plan_tracking(
            r,
            path,
            mode=mode,
            solver=name,
            rate=rate,
            duration=duration,
            period=period,
            radius=radius,
            lag=lag,
            seed=seed,
            params=solver_params,
        )
        with _track_progress() as progress:
            task = progress.add_task(f"{r.name} · {name} · {path} ({mode})", total=plan.steps, unit="ticks")
            phases: list = []

            def on_phase(phase_name: str) -> None:  # each phase after the loop gets its own line
                for done in phases:
                    progress.update(done, completed=1)
                phases.append(progress.add_task(f"  {phase_name}", total=1, unit="phase"))

            result = run_tracking(
                r,
                path,
                mode=mode,
                solver=name,
                seed=seed,
                plan=plan,
                progress=lambda k, total: progress.update(task, total=total, advance=k),
                anti_sway=anti_sway,
                phase=on_phase,
            )
            files = write_report(result, out, phase=on_phase)
            for done in phases:
                progress.update(done, completed=1)
        summary = result.summary()
        if json_out:
            print_json(dict(summary, files={k: str(v) for k, v in files.items()}))
            return
        console.print(f"[bold]Tracking: {r.name}[/] · {escape(result.settings_text())}", highlight=False)
        table = Table(title_justify="left")
        table.add_column("quantity", no_wrap=True)
        table.add_column("value", justify="right", no_wrap=True)
        size = (
            (
                f"radius {plan.radius:g}"
                + (" (largest wholly reachable)" if plan.radius_auto else "")
                + f", period {plan.period:.3g} s"
            )
            if plan.radius is not None
            else "from the CSV file"
        )
        table.add_row("path / mode / rate", f"{result.path} / {result.mode} / {result.rate:g} Hz")
        table.add_row("path size", size)
        table.add_row("duration / steps", f"{summary['duration_s']:.3g} s / {summary['steps']}")
        table.add_row("RMSE", _len(summary["rmse_m"]))
        table.add_row("max error", _len(summary["max_error_m"]))
        table.add_row("reachable share of the path", f"{summary['reachable_fraction'] * 100:.1f} %")
        table.add_row(
            "RMSE / max vs closest reachable",
            f"{_len(summary['rmse_vs_reachable_m'])} / {_len(summary['max_vs_reachable_m'])}",
        )
        table.add_row("RMSE without the lag", _len(summary["rmse_lag_compensated_m"]))
        table.add_row("lag", _dur(summary["lag_s"]))
        table.add_row(
            "solve time median / p95",
            f"{_dur(summary['solve_time_s']['median'])} / {_dur(summary['solve_time_s']['p95'])}",
        )
        table.add_row(
            "limit violations (position / velocity)",
            f"{summary['limit_violations']} / {summary['velocity_violations']}",
        )
        if result.mode == "velocity":
            table.add_row("of which tool step / command step", f"{summary['step_violations']} / "
                          f"{summary['stream_violations']} (guarded ticks {summary['guarded_steps']})")
        print_table(table)
        console.print(f"report: [bold]{escape(str(files['html']))}[/] (CSV, JSON and PNGs beside it)", highlight=False)
