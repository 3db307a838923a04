"""``dhkit grid-report`` and ``dhkit track-report``: the paper's Fig. 5 and Fig. 4b for any robot and solver."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from dhkit_cli.common import console, err_console, errors_to_exit, fail, load, print_json
from rich import box
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

SolverOpt = Annotated[list[str] | None, typer.Option(
    "--solver", "-s", help="Solver name (ga, memetic, dls, placo, or a plugin); repeat to compare several.")]
ParamOpt = Annotated[list[str] | None, typer.Option(
    "--param", "-p", help="A solver parameter KEY=VALUE (e.g. max_generations=50); repeatable.")]
TimeLimitOpt = Annotated[float | None, typer.Option(
    "--time-limit", help="The solver's time limit per solve [s] (default: the solver's own).")]
ToleranceOpt = Annotated[float | None, typer.Option(
    "--tolerance", help="The solver's success tolerance [m] (default 1e-3).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the summary as JSON (SI units) instead of a table.")]


def parse_params(items: list[str] | None) -> dict[str, Any]:
    """``["a=1", "b=0.5", "c=true", "d=none"]`` -> ``{"a": 1, "b": 0.5, "c": True, "d": None}``."""
    from dhkit.errors import InvalidParameterError

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise InvalidParameterError(f"--param '{item}' is not KEY=VALUE")
        text = raw.strip()
        value: Any
        if text.lower() in ("true", "false"):
            value = text.lower() == "true"
        elif text.lower() in ("none", "null"):
            value = None
        else:
            try:
                value = int(text)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    value = text
        out[key.strip()] = value
    return out


def _solver_params(params, time_limit, tolerance) -> dict[str, Any]:
    out = parse_params(params)
    if time_limit is not None:
        out["time_limit"] = time_limit
    if tolerance is not None:
        out["tolerance"] = tolerance
    return out


def _progress(unit: str) -> Progress:
    # on stderr: stdout carries the results (a table, or JSON for scripts)
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn(unit), TimeElapsedColumn(), console=err_console, transient=False)


def _mm(value) -> str:
    """A length [m] or time [s] shown in mm or ms, short enough for a table."""
    if value is None:
        return "-"
    milli = value * 1e3
    return "<0.01" if abs(milli) < 0.01 else f"{milli:.3g}"


def _grid_table(rows: list[dict[str, Any]]) -> Table:
    table = Table(title="Grid report: solver error against the best achievable (mm, ms)",
                  title_justify="left", box=box.SIMPLE_HEAD, padding=(0, 1),
                  collapse_padding=True, pad_edge=False)
    table.caption = ("N: targets; reach: reachable; ≤1mm: within 1 mm of the best achievable; ok: success "
                     "claimed; viol: joint-limit violations; t-lim: stopped by the time limit; exc95/excmax: p95/max excess error \\[mm]; "
                     "t50/t95: median/p95 solve time \\[ms]")
    table.caption_justify = "left"
    for col in ("robot", "solver", "N", "reach", "≤1mm", "ok", "viol", "t-lim", "exc95", "excmax",
                "t50", "t95"):
        table.add_column(col, justify="left" if col in ("robot", "solver") else "right", no_wrap=col != "solver",
                         min_width=7 if col == "solver" else None)
    for r in rows:
        ok = r["within_1mm_of_best"] == r["targets"]
        table.add_row(r["robot"], r["solver"] + ("\n(warm)" if r["warm"] else ""), str(r["targets"]),
                      str(r["reachable"]),
                      f"[{'green' if ok else 'yellow'}]{r['within_1mm_of_best']}[/]", str(r["success"]),
                      f"[{'green' if r['limit_violations'] == 0 else 'red'}]{r['limit_violations']}[/]",
                      str(r["time_limit_hits"]), _mm(r["excess_p95_m"]), _mm(r["excess_max_m"]),
                      _mm(r["time_median_s"]), _mm(r["time_p95_s"]))
    return table


def _show_in_meshcat(robot, result) -> None:
    """The error cloud in the Meshcat view beside the robot, until Ctrl-C.

    Uses ``dhkit.viz.meshcat_view.show_error_cloud(robot, targets, error, best=...)`` when the viewer
    offers it; otherwise the viewer's ``open_view`` with a point cloud added here. Any problem with
    the (optional) viewer is reported in one line and never fails the report.
    """
    import time

    from dhkit.reports.plots import error_colours

    try:
        from dhkit.viz import meshcat_view

        show = getattr(meshcat_view, "show_error_cloud", None)
        if show is not None:
            handle = show(robot, result.targets, result.error, best=result.best)
            url = getattr(handle, "web_url", None) or getattr(handle, "url", None)
            if url:
                console.print(f"error cloud in Meshcat: {url}")
            return
        import meshcat.geometry as g

        with meshcat_view.open_view(robot) as view:
            colours = error_colours(result.error).T.astype("float32")
            size = 0.012 * float(robot.workspace.scale)
            view.scene.vis[view.scene.path("error_cloud")].set_object(
                g.PointCloud(result.targets.T.astype("float32"), colours, size=size))
            console.print(f"error cloud of {result.label} in Meshcat: [bold]{view.web_url}[/] "
                          "(colour = error, as in error_scatter.png); Ctrl-C to go on", highlight=False)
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
        robot: Annotated[list[str], typer.Option("--robot", "-r", help="A shipped robot, a robot XML file, or 'all'; repeatable.")],
        solver: SolverOpt = None,
        n: Annotated[int, typer.Option("--n", help="Targets per axis: n^3 equally spaced targets, corners included.")] = 8,
        seed: Annotated[int, typer.Option("--seed", help="Seed: each target's solver RNG is drawn from (seed, target index).")] = 0,
        jobs: Annotated[int, typer.Option("--jobs", "-j", help="Processes (cold start only); results equal a 1-process run.")] = 1,
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder (CSV, JSON, PNGs, report.html).")] = Path("reports/grid"),
        warm: Annotated[bool, typer.Option("--warm", help="Warm start: visit the targets in snake order, each solve starting from the last (one process).")] = False,
        params: ParamOpt = None,
        time_limit: TimeLimitOpt = None,
        tolerance: ToleranceOpt = None,
        view: Annotated[bool, typer.Option("--view", help="Also show the error cloud in the Meshcat view (if available).")] = False,
        json_out: JsonOpt = False,
    ) -> None:
        """Solve n^3 targets filling the workspace box; compare with the best achievable (the paper's Fig. 5).

        Writes targets.csv, summary.json, PNG plots and a self-contained report.html to OUT; with several
        robots or solvers, one sub-folder per run and a comparison report.html.
        """
        from dhkit import shipped_robots
        from dhkit.reports.grid import comparison_row, solve_grid, write_comparison, write_report
        from dhkit.reports.html import run_folder
        from dhkit.reports.reference import reference

        names = [name for r in robot for name in (shipped_robots() if r == "all" else [r])]
        robots = [load(name) for name in dict.fromkeys(names)]
        solvers = list(dict.fromkeys(solver or ["memetic"]))
        solver_params = _solver_params(params, time_limit, tolerance)
        if warm and jobs > 1:
            fail("--warm follows the snake path in one process: drop --jobs or use --jobs 1")
        results, files = [], []
        several = len(robots) * len(solvers) > 1
        with _progress("targets") as progress:
            for r in robots:
                targets = r.workspace.grid(n)
                ref_task = progress.add_task(f"{r.name}: best achievable (cached)", total=None)
                ref = reference(r, targets)
                progress.update(ref_task, total=targets.shape[0], completed=targets.shape[0])
                for name in solvers:
                    task = progress.add_task(f"{r.name} · {name}", total=targets.shape[0])
                    result = solve_grid(r, name, n=n, seed=seed, jobs=jobs, warm=warm, params=solver_params,
                                        reference=ref, progress=lambda k, t=task: progress.advance(t, k))
                    folder = out / run_folder(result) if several else out
                    files.append(write_report(result, folder, extra={"jobs": jobs}))
                    results.append(result)
        rows = [comparison_row(res) for res in results]
        comparison = write_comparison(results, out) if several else None
        if json_out:
            print_json({"runs": [dict(res.summary(), files={k: str(v) for k, v in f.items()})
                                 for res, f in zip(results, files, strict=True)],
                        "comparison": {k: str(v) for k, v in comparison.items()} if comparison else None})
            return
        console.print(_grid_table(rows))
        report = comparison["html"] if comparison else files[0]["html"]
        console.print(f"report: [bold]{report}[/] (CSV, JSON and PNGs beside it)", highlight=False)
        if view:
            by_name = {r.name: r for r in robots}
            for res in results:
                _show_in_meshcat(by_name[res.robot], res)

    @app.command("track-report")
    @errors_to_exit
    def track_report_cmd(
        robot: Annotated[str, typer.Option("--robot", "-r", help="A shipped robot or a robot XML file.")],
        path: Annotated[str, typer.Option("--path", help="circle, line, figure8, or a CSV file (t, x, y, z columns in [-1, 1]).")] = "circle",
        mode: Annotated[str, typer.Option("--mode", help="position (stick = tool position) or velocity (stick = tool velocity).")] = "position",
        solver: Annotated[str, typer.Option("--solver", "-s", help="Solver name.")] = "memetic",
        rate: Annotated[float, typer.Option("--rate", help="Control rate [Hz].")] = 50.0,
        duration: Annotated[float | None, typer.Option("--duration", help="Length of the run [s] (default: one period, or the CSV's length).")] = None,
        period: Annotated[float | None, typer.Option("--period", help="Period of the scripted path [s] (default: slow enough for the joints, at least 8 s).")] = None,
        radius: Annotated[float, typer.Option("--radius", help="Size of the scripted path in input units (0, 1].")] = 0.5,
        lag: Annotated[float | None, typer.Option("--lag", help="First-order lag of the simulated joints [s] (default: none).")] = None,
        seed: Annotated[int, typer.Option("--seed", help="Solver seed.")] = 0,
        params: ParamOpt = None,
        time_limit: TimeLimitOpt = None,
        tolerance: ToleranceOpt = None,
        out: Annotated[Path, typer.Option("--out", "-o", help="Output folder (CSV, JSON, PNGs, report.html).")] = Path("reports/track"),
        json_out: JsonOpt = False,
    ) -> None:
        """Track a scripted input through the live control loop; desired vs actual X, Y, Z (the paper's Fig. 4b)."""
        from dhkit.reports.tracking import run_tracking, write_report

        r = load(robot)
        solver_params = _solver_params(params, time_limit, tolerance)
        with _progress("ticks") as progress:
            task = progress.add_task(f"{r.name} · {solver} · {path} ({mode})", total=None)
            result = run_tracking(r, path, mode=mode, solver=solver, rate=rate, duration=duration,
                                  period=period, radius=radius, lag=lag, seed=seed, params=solver_params,
                                  progress=lambda k, total: progress.update(task, total=total, advance=k))
        files = write_report(result, out)
        summary = result.summary()
        if json_out:
            print_json(dict(summary, files={k: str(v) for k, v in files.items()}))
            return
        table = Table(title=f"Tracking: {r.name} · {result.settings_text()}", title_justify="left")
        table.add_column("quantity")
        table.add_column("value", justify="right")
        table.add_row("path / mode / rate", f"{result.path} / {result.mode} / {result.rate:g} Hz")
        table.add_row("duration / steps", f"{summary['duration_s']:.3g} s / {summary['steps']}")
        table.add_row("RMSE \\[mm]", _mm(summary["rmse_m"]))
        table.add_row("max error \\[mm]", _mm(summary["max_error_m"]))
        table.add_row("reachable share of the path", f"{summary['reachable_fraction'] * 100:.1f} %")
        table.add_row("RMSE / max vs closest reachable \\[mm]",
                      f"{_mm(summary['rmse_vs_reachable_m'])} / {_mm(summary['max_vs_reachable_m'])}")
        table.add_row("RMSE without the lag \\[mm]", _mm(summary["rmse_lag_compensated_m"]))
        table.add_row("lag \\[ms]", f"{summary['lag_s'] * 1e3:.0f}")
        table.add_row("solve time median / p95 \\[ms]",
                      f"{_mm(summary['solve_time_s']['median'])} / {_mm(summary['solve_time_s']['p95'])}")
        table.add_row("limit violations (position / velocity)",
                      f"{summary['limit_violations']} / {summary['velocity_violations']}")
        console.print(table)
        console.print(f"report: [bold]{files['html']}[/] (CSV, JSON and PNGs beside it)", highlight=False)
