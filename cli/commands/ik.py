"""``dhkit ik`` (solve one target or a CSV of targets) and ``dhkit bench`` (the IK grid benchmark)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from dhkit.reports.ik import achieved, stop_text, zones_containing
from dhkit.solvers import DEFAULT_SOLVER  # the one default of every command
from dhkit.solvers.spec import weights_params
from dhkit_cli.commands.serve import WeightsOpt
from dhkit_cli.common import (
    SOLVER_HELP,
    _columns_console,
    check_out_file,
    console,
    errors_to_exit,
    fail,
    fmt,
    load,
    print_json,
    print_table,
)

RobotArg = Annotated[
    str, typer.Argument(help="A shipped robot name (`dhkit robots` lists them) or a path to a robot XML file.")
]
SolverOpt = Annotated[
    str,
    typer.Option(
        "--solver",
        "-s",
        help=SOLVER_HELP,
    ),
]
SeedOpt = Annotated[
    int, typer.Option("--seed", help="Seed of the solver's random numbers, >= 0 (same seed, same answer).")
]
EXIT_MISSED = 3  # ik: the answer is further than the tolerance from the best achievable (docs/cli-json.md)
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON (SI units: m, rad, s); keys in docs/cli-json.md.")]


def parse_xyz(values: list[str]) -> list[float]:
    """The X Y Z arguments as numbers. An unknown option lands here (negative numbers must pass
    through as arguments): it is told as one, exit 2, not as a bad number."""
    out = []
    for raw in values:
        try:
            out.append(float(raw))
        except ValueError:
            if raw.startswith("-"):
                fail(f"No such option: {raw.split('=')[0]} (see 'dhkit ik --help')", code=2)
            fail(f"Invalid value for 'X Y Z': '{raw}' is not a number (see 'dhkit ik --help')", code=2)
    return out


def check_seed(seed: int) -> None:
    if seed < 0:
        fail(f"--seed must be an integer >= 0 (numpy's seeds are non-negative); got {seed}")


def bench_table(rows, title: str = "IK grid benchmark") -> Table:
    """The benchmark rows as a rich table (times and errors with their units); notes go below it."""
    from dhkit.reports.units import duration_text, length_text

    table = Table(title=title, title_justify="left")
    for col in (
        "robot",
        "solver",
        "mode",
        "median time",
        "p95 time",
        "median err",
        "p95 err",
        "max err",
        "within 1 mm of best",
        "limit viol.",
        "wrong claims",
        "at time limit",
    ):
        table.add_column(col, justify="left" if col in ("robot", "solver", "mode") else "right", no_wrap=True)
    notes = []
    for r in rows:
        if r.note:
            notes.append(f"{r.robot} {r.solver} {r.mode}: {r.note}")
            table.add_row(r.robot, r.solver, r.mode, f"[yellow]see note {len(notes)}[/]", *[""] * 8)
            continue
        table.add_row(
            r.robot,
            r.solver,
            r.mode,
            duration_text(r.median_time_s),
            duration_text(r.p95_time_s),
            length_text(r.median_error),
            length_text(r.p95_error),
            length_text(r.max_error),
            f"{r.within}/{r.targets}",
            str(r.violations),
            str(r.wrong_claims),
            "-" if r.at_time_limit is None else str(r.at_time_limit),
        )
    if notes:
        from rich.markup import escape

        table.caption = "\n".join(f"note {i}: {escape(n)}" for i, n in enumerate(notes, start=1))
        table.caption_justify = "left"
    return table


def register(app: typer.Typer) -> None:
    @app.command("ik", context_settings={"ignore_unknown_options": True})
    @errors_to_exit
    def ik_cmd(
        robot: RobotArg,
        xyz: Annotated[
            list[str] | None,
            typer.Argument(
                help="Target tool position X Y Z \\[m] in the robot's base frame; negative values work.",
                show_default=False,
                metavar="X Y Z",
            ),
        ] = None,
        rpy: Annotated[
            tuple[float, float, float] | None,
            typer.Option(
                "--rpy",
                help="Also ask for this tool orientation: roll pitch yaw \\[deg] (served as well as the arm's DOF "
                "allow).",
                show_default=False,
            ),
        ] = None,
        solver: SolverOpt = DEFAULT_SOLVER,
        seed: SeedOpt = 0,
        targets: Annotated[
            Path | None,
            typer.Option(
                "--targets",
                help="A CSV file (UTF-8) with the header x,y,z (metres) or x,y,z,roll,pitch,yaw (metres, radians; "
                "roll-pitch-yaw as --rpy): solve every row in order, warm-starting each from the previous.",
            ),
        ] = None,
        time_limit: Annotated[
            float | None, typer.Option("--time-limit", help="Time limit per target \\[s] (default: the solver's own).")
        ] = None,
        tolerance: Annotated[float, typer.Option("--tolerance", help="Success tolerance \\[m].")] = 1e-3,
        reference: Annotated[
            bool,
            typer.Option(
                "--reference/--no-reference",
                help="Compare with the best achievable error (dhkit.reports.reference, cached).",
            ),
        ] = True,
        json_out: JsonOpt = False,
    ) -> None:
        """Inverse kinematics: joint values (in the robot file's units) that put the tool at X Y Z.

        Exit code 0: every answer is within the tolerance of the best achievable error (of the target
        itself when it is reachable; with --no-reference, of the target). Exit code 3: the solver
        stopped further away than that (the answer is still printed). Exit code 1: a bad value or
        file; exit code 2: a usage mistake such as an unknown option (either: one red line).
        """
        from dhkit.reports.ik import check_target_value, read_targets_csv, solve_targets
        from dhkit.solvers import make_solver
        from dhkit.solvers.spec import spec_with_params

        check_seed(seed)
        xyz = parse_xyz(xyz or [])
        r = load(robot)
        if (targets is None) == (len(xyz) == 0):
            fail("give either a target X Y Z or --targets FILE.csv")
        if targets is None and len(xyz) != 3:
            fail(f"a target is 3 numbers X Y Z [m]; got {len(xyz)}: {xyz}")
        for axis, value in zip("XYZ", xyz):
            check_target_value(value, where=f"target {axis}")
        if rpy is not None and not np.all(np.isfinite(rpy)):
            fail(f"--rpy must be three finite angles [deg]; got {list(rpy)}")
        name, params = spec_with_params(solver)
        params.update(seed=seed, tolerance=tolerance)
        if time_limit is not None:
            params["time_limit"] = time_limit
        if targets is not None:
            points, rows_rpy, rows_quat = read_targets_csv(targets)
            if (rows_rpy is not None or rows_quat is not None) and rpy is not None:
                fail(f"{targets} has orientation columns: leave out --rpy (or the columns)")
        else:
            points, rows_rpy, rows_quat = np.array([xyz], dtype=float), None, None
        rpy_rad = rows_rpy
        if rpy_rad is None and rpy is not None:  # --rpy [deg] asks every target for the same orientation
            rpy_rad = np.tile(np.radians(rpy), (len(points), 1))
        _ = r.workspace  # computed (and cached) here, not inside the first timed solve
        s = make_solver(name, r, **params)
        answers = solve_targets(r, s, points, rpy=rpy_rad, quaternions=rows_quat, reference=reference)
        if answers.warning is not None:
            console.print(f"[yellow]warning:[/] {answers.warning}")
        results, notes, best, ref, records = answers.results, answers.notes, answers.best, answers.ref, answers.records
        if json_out:
            print_json(records if targets is not None else records[0])
        else:
            unit = {True: r.spec.angle_unit, False: r.spec.length_unit}
            if targets is None:
                _print_one(r, s, results[0], None if best is None else best[0], None if ref is None else ref[0], unit)
            else:
                _print_many(r, results, best, unit)
            shown = set()
            for i, note in enumerate(notes):
                if note is not None and note["message"] not in shown:  # once per distinct note
                    shown.add(note["message"])
                    where = "" if targets is None else f"target {i + 1}: "
                    console.print(f"[yellow]note:[/] {where}{escape(note['message'])}", highlight=False)
        if not answers.achieved:
            raise typer.Exit(EXIT_MISSED)

    @app.command("bench")
    @errors_to_exit
    def bench_cmd(
        robot: Annotated[
            list[str] | None,
            typer.Option("--robot", "-r", help="Robot to benchmark; repeatable (default: every shipped robot)."),
        ] = None,
        solver: Annotated[
            list[str] | None,
            typer.Option(
                "--solver",
                "-s",
                help="Solver, optionally with parameters as NAME:KEY=VALUE,...; repeatable (default: all registered, "
                "plus ga:refresh=False).",
            ),
        ] = None,
        peers: Annotated[
            bool,
            typer.Option(
                "--peers/--no-peers", help="Include roboticstoolbox-python (ikine_LM) and ikpy where installed."
            ),
        ] = True,
        quick: Annotated[bool, typer.Option("--quick", help="4x4x4 = 64 targets instead of 8x8x8 = 512.")] = False,
        mode: Annotated[list[str] | None, typer.Option("--mode", help="cold and/or warm (default both).")] = None,
        seed: SeedOpt = 0,
        json_file: Annotated[
            Path | None, typer.Option("--json", help="Also write the rows as JSON (SI units) to this file.")
        ] = None,
        pose: Annotated[bool, typer.Option(
            "--pose", help="The full-pose benchmark (TRAC-IK's protocol) on the six arms instead of the grid; "
            "peers: placo, ikpy, rtb, pink, mink.")] = False,
        samples: Annotated[int, typer.Option("--samples", help="--pose: random poses per arm.")] = 10_000,
        jobs: Annotated[
            int,
            typer.Option(
                "--jobs", "-j", help="Dask worker processes for the runs (default 1: each run has the machine to "
                "itself, so its times are comparable).",
            ),
        ] = 1,
        weights: WeightsOpt = None,
    ) -> None:
        """The IK grid benchmark: every solver (and peer) on every robot, cold and warm, vs the best achievable."""
        import dhkit
        from dhkit.reports.bench import PEERS, default_bench_solvers, run_benchmark
        from dhkit.reports.units import duration_text
        from dhkit.solvers.spec import solver_spec

        check_seed(seed)
        if json_file is not None:
            check_out_file(json_file, "--json")  # before the benchmark, not after minutes of it
        if jobs < 1:
            fail(f"--jobs must be >= 1; got {jobs}")
        if pose:
            from dhkit.reports.pose import ARMS
            from dhkit_cli.commands.pose_bench import run_pose_cli

            if samples < 1:
                fail(f"--samples must be >= 1; got {samples}")
            run_pose_cli([load(name) for name in (robot or ARMS)], solver, peers=peers, samples=samples,
                         seed=seed, json_file=json_file)
            return
        robots = robot or dhkit.shipped_robots()
        modes = tuple(mode or ("cold", "warm"))
        bad = [m for m in modes if m not in ("cold", "warm")]
        if bad:
            fail(f"--mode must be cold or warm; got {', '.join(bad)}")
        specs = solver or default_bench_solvers()
        weight_params = weights_params(weights)
        if weight_params:  # every solver's label then records them ("dls:weights=1;1;4")
            from dhkit.solvers.spec import spec_with_weights

            specs = [spec_with_weights(spec, weight_params["weights"]) for spec in specs]
        loaded = [load(name) for name in robots]
        for spec in specs:  # every solver and parameter checked before the first solve
            name, params = solver_spec(spec)
            for rb in loaded:
                from dhkit.solvers import make_solver

                make_solver(name, rb, **params)
        grid = 4 if quick else 8

        def progress(row) -> None:
            status = row.note or (
                f"{row.within}/{row.targets} within 1 mm of the best, median {duration_text(row.median_time_s)}"
            )
            console.print(f"[dim]{row.robot} {row.solver} {row.mode}: {escape(status)}[/]", highlight=False)

        from rich.markup import escape

        rows = run_benchmark(
            loaded, specs, peers=PEERS if peers else (), modes=modes, grid=grid, seed=seed, jobs=jobs,
            progress=progress,
        )
        print_table(bench_table(rows, f"IK grid benchmark: {grid}^3 = {grid**3} targets per robot"))
        if json_file is not None:
            json_file.write_text(json.dumps([row.to_json() for row in rows], indent=2) + "\n")
            console.print(f"wrote {json_file}", highlight=False)


def _print_one(r, solver, res, best, ref, unit) -> None:
    from dhkit.reports.units import length_text

    table = Table(title=f"{r.name}, solver {res.solver}", title_justify="left")
    table.add_column("joint", no_wrap=True)
    table.add_column("value", justify="right", no_wrap=True)
    for j, v in zip(r.joints, r.to_file_units(res.q)):
        table.add_row(j.name, f"{0.0 if abs(v) < 5e-5 else v:.4f} {unit[bool(j.revolute)]}")
    print_table(table)
    console.print(f"target  \\[m]: {fmt(res.target)}")
    console.print(f"reached \\[m]: {fmt(res.position)}")
    tol = length_text(res.tolerance, 4)
    verdict = "[green]within[/]" if res.success else "[yellow]outside[/]"
    console.print(
        f"position error: {length_text(res.error, 4)} — {verdict} the {tol} tolerance; "
        f"{res.iterations} iterations, {res.time_s * 1e3:.2f} ms; {escape(stop_text(solver, res))}",
        highlight=False,
    )
    if res.orientation_error is not None:
        console.print(f"orientation error: {np.degrees(res.orientation_error):.2f} deg")
    if res.zones_hit:
        console.print(f"[red]inside keep-out zone[/] {', '.join(repr(z) for z in res.zones_hit)} "
                      f"(penetration {length_text(res.penetration, 4)})"
                      + ("" if solver.zone_check else ": this solver was told to ignore the zones (zones=false)"),
                      highlight=False)
    if best is None:
        console.print(
            "reachable: "
            + (
                "yes (reached within tolerance)"
                if res.success
                else "unknown (not reached; no best-achievable reference)"
            )
        )
        return
    from dhkit.reports.reference import REACHABLE_TOLERANCE

    if best < REACHABLE_TOLERANCE:
        console.print(
            "reachable: [green]yes[/]" + ("" if res.success else " [yellow](but this solver did not reach it)[/]")
        )
        return
    gap = res.error - best
    if ref is not None and ref - best > 1e-6:  # this answer beat the reference's estimate (by > 1 µm)
        where = f"this answer is that point (the reference's own estimate was {length_text(ref - best, 4)} further)"
    elif gap > 1e-6:
        where = f"this answer is {length_text(gap, 4)} further"
    else:
        where = "this answer is that closest point"
    inside = zones_containing(r, res.target)
    zone = (f"the target is inside keep-out zone {', '.join(repr(z) for z in inside)}, which the tool may not "
            "enter; ") if inside else ""
    console.print(
        f"reachable: [red]no[/] — {zone}the closest reachable point is {length_text(best, 4)} from the target; "
        f"{where}",
        highlight=False,
    )


def escape(text: str) -> str:
    from rich.markup import escape as _escape

    return _escape(text)


def _print_many(r, results, best, unit) -> None:
    """The targets table; at a narrow width (80 columns) lists wrap at their commas, no cell breaks."""
    from rich import box

    from dhkit.reports.units import length_text

    units = "/".join(sorted({unit[bool(j.revolute)] for j in r.joints}))
    pose = any(res.orientation_error is not None for res in results)
    lists = ("target \\[m]", f"q \\[{units}]")
    columns = ["#", *lists, "error", "best", "at best", "ms", "stop"]
    rows = []
    for i, res in enumerate(results):
        error = length_text(res.error, 4)
        if res.orientation_error is not None:  # the orientation's error below the position's
            error += f"\n{np.degrees(res.orientation_error):.1f} deg"
        rows.append((
            str(i + 1),
            fmt(res.target, 3),
            fmt(r.to_file_units(res.q), 2),
            error,
            "-" if best is None else length_text(best[i], 4),
            "yes" if achieved(res, None if best is None else best[i]) else "[yellow]no[/]",
            f"{res.time_s * 1e3:.1f}",
            escape(res.reason.split(":")[0]),  # the reason's word; the whole sentence is in --json
        ))
    table = Table(
        title=f"{r.name}, solver {results[0].solver}: {len(results)} targets, warm-started in order",
        title_justify="left",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        collapse_padding=True,
    )
    for col in columns:
        wraps = col in lists
        widest = max(len(row[columns.index(col)].split("\n")[0]) for row in rows)
        table.add_column(col, justify="left" if wraps or col in ("at best", "stop") else "right",
                         no_wrap=not wraps, min_width=min(widest, 14) if wraps else None)
    for row in rows:
        table.add_row(*row)
    tol = length_text(results[0].tolerance, 4)
    orient = " (below it: the angle to the asked orientation)" if pose else ""
    legend = (
        f"error: |target - reached|{orient}; best: the best achievable error (0 when reachable); at best: within "
        f"{tol} of it, i.e. as close as this robot gets (for an unreachable target, not at the target); stop: the "
        "solver's reason (in full with --json)"
        if best is not None
        else f"error: |target - reached|{orient}; at best: within {tol} of the target (--no-reference: no "
        "best-achievable error); stop: the solver's reason (in full with --json)"
    )
    print_table(table, fit=True)
    _columns_console().print(legend, soft_wrap=False, highlight=False)
