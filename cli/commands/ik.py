"""``dhkit ik`` (solve one target or a CSV of targets) and ``dhkit bench`` (the IK grid benchmark)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer
from dhkit_cli.common import console, errors_to_exit, fail, fmt, load, print_json
from rich.table import Table

RobotArg = Annotated[str, typer.Argument(help="A shipped robot name (knuckle, scara, youbot) or a path to a robot XML file.")]
SolverOpt = Annotated[str, typer.Option("--solver", "-s", help="Solver name: dls, memetic, ga, placo, or a plugin's.")]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the solver's random numbers (same seed, same answer).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON (SI units: m, rad, s); keys in docs/cli-json.md.")]


def read_targets_csv(path: Path) -> np.ndarray:
    """Targets ``(N, 3)`` [m] from a CSV whose header is ``x,y,z``; errors name ``file:line``."""
    from dhkit.errors import DHKitError

    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise DHKitError(f"{path}: cannot read the targets file: {exc.strerror or exc}") from None
    rows = list(csv.reader(text.splitlines()))
    header = [c.strip().lower() for c in rows[0]] if rows else []
    if header != ["x", "y", "z"]:
        raise DHKitError(f"{path}:1: the header must be 'x,y,z' (metres); got '{','.join(rows[0]) if rows else ''}'")
    targets = []
    for line, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue  # blank lines are harmless
        if len(row) != 3:
            raise DHKitError(f"{path}:{line}: expected 3 values x,y,z; got {len(row)}: '{','.join(row)}'")
        try:
            values = [float(c) for c in row]
        except ValueError:
            raise DHKitError(f"{path}:{line}: not a number in '{','.join(row)}' (x,y,z in metres)") from None
        if not all(np.isfinite(values)):
            raise DHKitError(f"{path}:{line}: non-finite value in '{','.join(row)}'")
        targets.append(values)
    if not targets:
        raise DHKitError(f"{path}: no targets after the header 'x,y,z'")
    return np.array(targets)


def _best(robot, targets: np.ndarray):
    """Best achievable errors ``(N,)`` [m] from the reference, or ``None`` if it is not available."""
    try:
        from dhkit.reports.reference import best_achievable
    except ImportError:
        return None
    return best_achievable(robot, targets)


def _record(result, best) -> dict:
    out = result.to_json()
    if best is not None:
        from dhkit.reports.reference import REACHABLE_TOLERANCE

        out["best_error"] = float(best)
        out["reachable"] = bool(best < REACHABLE_TOLERANCE)
    return out


def bench_table(rows, title: str = "IK grid benchmark") -> Table:
    """The benchmark rows as a rich table (times in ms, errors in mm)."""
    table = Table(title=title, title_justify="left")
    for col in ("robot", "solver", "mode", "median ms", "p95 ms", "median err mm", "p95 err mm",
                "max err mm", "within 1 mm", "limit viol.", "wrong claims", "at time limit"):
        table.add_column(col, justify="left" if col in ("robot", "solver", "mode") else "right")

    def ms(v):
        return "-" if v is None else f"{v * 1e3:.3g}" if v < 1 else f"{v * 1e3:.0f}"

    def mm(v):
        return "-" if v is None else f"{v * 1e3:.3f}" if v < 1 else f"{v * 1e3:.0f}"

    for r in rows:
        if r.note:
            table.add_row(r.robot, r.solver, r.mode, f"[yellow]{r.note}[/]", *[""] * 8)
            continue
        table.add_row(r.robot, r.solver, r.mode, ms(r.median_time_s), ms(r.p95_time_s), mm(r.median_error),
                      mm(r.p95_error), mm(r.max_error), f"{r.within}/{r.targets}", str(r.violations),
                      str(r.wrong_claims), "-" if r.at_time_limit is None else str(r.at_time_limit))
    return table


def default_bench_solvers() -> list[str]:
    """Every registered solver, plus the paper's bare GA carry-over (no immigrants) to show its effect."""
    from dhkit.solvers import available_solvers

    names = available_solvers()
    return names + (["ga:refresh=False"] if "ga" in names else [])


def register(app: typer.Typer) -> None:
    @app.command("ik", context_settings={"ignore_unknown_options": True})
    @errors_to_exit
    def ik_cmd(
        robot: RobotArg,
        xyz: Annotated[Optional[list[float]], typer.Argument(
            help="Target tool position X Y Z \\[m] in the robot's base frame; negative values work.",
            show_default=False)] = None,
        rpy: Annotated[Optional[tuple[float, float, float]], typer.Option(
            "--rpy", help="Also ask for this tool orientation: roll pitch yaw \\[deg] (served as well as the arm's DOF allow).",
            show_default=False)] = None,
        solver: SolverOpt = "dls",
        seed: SeedOpt = 0,
        targets: Annotated[Optional[Path], typer.Option(
            "--targets", help="A CSV file with the header x,y,z (metres): solve every row in order, warm-starting each from the previous.")] = None,
        time_limit: Annotated[Optional[float], typer.Option("--time-limit", help="Time limit per target \\[s] (default: the solver's own).")] = None,
        tolerance: Annotated[float, typer.Option("--tolerance", help="Success tolerance \\[m].")] = 1e-3,
        reference: Annotated[bool, typer.Option("--reference/--no-reference", help="Compare with the best achievable error (dhkit.reports.reference, cached).")] = True,
        json_out: JsonOpt = False,
    ) -> None:
        """Inverse kinematics: joint values (in the robot file's units) that put the tool at X Y Z."""
        from dhkit.errors import DHKitError
        from dhkit.solvers import make_solver

        r = load(robot)
        if (targets is None) == (xyz is None or len(xyz) == 0):
            fail("give either a target X Y Z or --targets FILE.csv")
        if targets is None and len(xyz) != 3:
            fail(f"a target is 3 numbers X Y Z \\[m]; got {len(xyz)}: {xyz}")
        params = {"seed": seed, "tolerance": tolerance}
        if time_limit is not None:
            params["time_limit"] = time_limit
        _ = r.workspace  # computed (and cached) here, not inside the first timed solve
        s = make_solver(solver, r, **params)
        rpy_rad = np.radians(rpy) if rpy is not None else None
        points = read_targets_csv(targets) if targets is not None else np.array([xyz], dtype=float)
        results = [s.position(p, rpy=rpy_rad) for p in points]  # each warm-starts from the previous
        best = None
        if reference:
            try:
                best = _best(r, points)
            except DHKitError as exc:
                console.print(f"[yellow]warning:[/] no best-achievable reference: {exc}")
        records = [_record(res, None if best is None else best[i]) for i, res in enumerate(results)]
        if json_out:
            print_json(records if targets is not None else records[0])
            return
        unit = {True: r.spec.angle_unit, False: r.spec.length_unit}
        if targets is None:
            _print_one(r, results[0], None if best is None else best[0], unit)
        else:
            _print_many(r, results, best, unit)

    @app.command("bench")
    @errors_to_exit
    def bench_cmd(
        robot: Annotated[Optional[list[str]], typer.Option("--robot", "-r", help="Robot to benchmark; repeatable (default: every shipped robot).")] = None,
        solver: Annotated[Optional[list[str]], typer.Option("--solver", "-s", help="Solver, optionally with parameters as NAME:KEY=VALUE,...; repeatable (default: all registered, plus ga:refresh=False).")] = None,
        peers: Annotated[bool, typer.Option("--peers/--no-peers", help="Include roboticstoolbox-python (ikine_LM) and ikpy where installed.")] = True,
        quick: Annotated[bool, typer.Option("--quick", help="4x4x4 = 64 targets instead of 8x8x8 = 512.")] = False,
        mode: Annotated[Optional[list[str]], typer.Option("--mode", help="cold and/or warm (default both).")] = None,
        seed: SeedOpt = 0,
        json_file: Annotated[Optional[Path], typer.Option("--json", help="Also write the rows as JSON (SI units) to this file.")] = None,
    ) -> None:
        """The IK grid benchmark: every solver (and peer) on every robot, cold and warm, vs the best achievable."""
        import dhkit
        from dhkit.reports.bench import PEERS, run_benchmark

        robots = robot or dhkit.shipped_robots()
        modes = tuple(mode or ("cold", "warm"))
        bad = [m for m in modes if m not in ("cold", "warm")]
        if bad:
            fail(f"--mode must be cold or warm; got {', '.join(bad)}")
        loaded = [load(name) for name in robots]
        grid = 4 if quick else 8

        def progress(row) -> None:
            status = row.note or (f"{row.within}/{row.targets} within 1 mm, median "
                                  f"{row.median_time_s * 1e3:.3g} ms")
            console.print(f"[dim]{row.robot} {row.solver} {row.mode}: {status}[/]", highlight=False)

        rows = run_benchmark(loaded, solver or default_bench_solvers(), peers=PEERS if peers else (),
                             modes=modes, grid=grid, seed=seed, progress=progress)
        console.print(bench_table(rows, f"IK grid benchmark: {grid}^3 = {grid ** 3} targets per robot"))
        if json_file is not None:
            json_file.write_text(json.dumps([row.to_json() for row in rows], indent=2) + "\n")
            console.print(f"wrote {json_file}")


def _print_one(r, res, best, unit) -> None:
    table = Table(title=f"{r.name}, solver {res.solver}", title_justify="left")
    table.add_column("joint")
    table.add_column("value", justify="right")
    for j, v in zip(r.joints, r.to_file_units(res.q)):
        table.add_row(j.name, f"{0.0 if abs(v) < 5e-5 else v:.4f} {unit[bool(j.revolute)]}")
    console.print(table)
    console.print(f"target  \\[m]: {fmt(res.target)}")
    console.print(f"reached \\[m]: {fmt(res.position)}")
    console.print(f"error: {res.error * 1e3:.3f} mm ({'within' if res.success else 'outside'} the "
                  f"{res.tolerance * 1e3:g} mm tolerance); {res.iterations} iterations, "
                  f"{res.time_s * 1e3:.2f} ms, {res.reason}", highlight=False)
    if res.orientation_error is not None:
        console.print(f"orientation error: {np.degrees(res.orientation_error):.2f} deg")
    if best is None:
        console.print("reachable: " + ("yes (reached within tolerance)" if res.success else
                                       "unknown (not reached; no best-achievable reference)"))
        return
    from dhkit.reports.reference import REACHABLE_TOLERANCE

    if best < REACHABLE_TOLERANCE:
        console.print("reachable: [green]yes[/]" + ("" if res.success else
                                                     " [yellow](but this solver did not reach it)[/]"))
    else:
        gap = res.error - best
        console.print(f"reachable: [red]no[/]: the closest reachable point is {best:.4f} m away"
                      + (f"; this answer is {gap * 1e3:.3f} mm further" if gap > 1e-6 else " (this answer)"))


def _print_many(r, results, best, unit) -> None:
    units = "/".join(sorted({unit[bool(j.revolute)] for j in r.joints}))
    table = Table(title=f"{r.name}, solver {results[0].solver}: {len(results)} targets, warm-started in order",
                  title_justify="left")
    for col in ("#", "target \\[m]", f"q \\[{units}]", "error mm", "best mm", "ok", "ms", "reason"):
        table.add_column(col, justify="right" if col in ("#", "error mm", "best mm", "ms") else "left",
                         no_wrap=col != "reason", overflow="ellipsis" if col == "reason" else "fold")
    for i, res in enumerate(results):
        table.add_row(str(i + 1), fmt(res.target, 3), fmt(r.to_file_units(res.q), 2), f"{res.error * 1e3:.3f}",
                      "-" if best is None else f"{best[i] * 1e3:.3f}", "yes" if res.success else "no",
                      f"{res.time_s * 1e3:.2f}", res.reason)
    console.print(table)
