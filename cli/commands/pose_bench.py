"""``dhkit bench --pose``: the full-pose benchmark (TRAC-IK's protocol) as a rich table."""

from __future__ import annotations

from rich.markup import escape
from rich.table import Table

from dhkit_cli.common import console


def pose_table(rows, samples: int) -> Table:
    """The pose rows, TRAC-IK's published figures beside each arm they exist for; notes below."""
    from dhkit.reports.pose import ORIENTATION_TOL, POSITION_TOL, TIME_LIMIT, TRAC_IK

    table = Table(title=f"Full-pose IK, TRAC-IK's protocol: {samples} random reachable poses per arm, "
                        f"{POSITION_TOL:g} m and {ORIENTATION_TOL:g} rad, <= {TIME_LIMIT * 1e3:g} ms, "
                        "seeded from mid-limits", title_justify="left")
    for col in ("robot", "solver", "solved", "any time", "mean ms", "CPU ms", "med. ms", "p95 ms", "viol.",
                "wrong", "> 5 ms"):
        table.add_column(col, justify="left" if col in ("robot", "solver") else "right", no_wrap=True)
    notes, last = [], None
    for r in rows:
        if last is not None and r.robot != last:
            _trac(table, last, TRAC_IK)
            table.add_section()
        last = r.robot
        if r.note:
            notes.append(f"{r.robot} {r.solver}: {r.note}")
            table.add_row(r.robot, r.solver, f"[yellow]see note {len(notes)}[/]", *[""] * 8)
            continue
        table.add_row(r.robot, r.solver, f"{100 * r.rate:.2f} %", f"{100 * r.accurate / r.samples:.2f} %",
                      f"{r.mean_time_s * 1e3:.3f}", "-" if r.mean_cpu_s is None else f"{r.mean_cpu_s * 1e3:.3f}",
                      f"{r.median_time_s * 1e3:.3f}", f"{r.p95_time_s * 1e3:.3f}", str(r.violations),
                      "-" if r.wrong_claims is None else str(r.wrong_claims), str(r.over_time))
    if last is not None:
        _trac(table, last, TRAC_IK)
    caption = ["solved: both tolerances, inside the limits, within 5 ms; any time: the same without the 5 ms; "
               "viol.: answers outside the joint limits; wrong: success claimed, FK re-check failed. "
               "Times are wall-clock per solve in this process on this machine, the solvers interleaved target by "
               "target (shared CPU: compare rows of one run); CPU ms: the process's CPU time per solve, all "
               "threads (TRAC-IK runs two per call). '-': the solver makes no success claim. TRAC-IK published: its "
               "authors' figures (C++, their machine); the pytracik row is TRAC-IK run here."]
    caption += [f"note {i}: {escape(n)}" for i, n in enumerate(notes, start=1)]
    table.caption = "\n".join(caption)
    table.caption_justify = "left"
    return table


def _trac(table: Table, robot: str, figures) -> None:
    if robot in figures:
        arm, rate, ms = figures[robot]
        table.add_row(robot, f"[dim]TRAC-IK published ({arm})[/]", f"[dim]{rate:.2f} %[/]", "[dim]-[/]",
                      f"[dim]{ms:.2f}[/]", *["[dim]-[/]"] * 6)


def run_pose_cli(robots, solver_specs, *, peers, samples: int, seed: int, json_file=None) -> list:
    """Run and print; ``solver_specs`` as for ``dhkit bench --solver`` (default: every registered solver);
    ``peers``: True (all of :data:`~dhkit.reports.pose.PEERS`), False, or a list of their names."""
    import json

    from dhkit.reports.pose import PEERS, run_pose_benchmark
    from dhkit.solvers import available_solvers
    from dhkit.solvers.spec import solver_spec

    solvers = [solver_spec(s) for s in (solver_specs or available_solvers())]

    def progress(row) -> None:
        status = row.note or (f"{row.solved}/{row.samples} solved, mean {row.mean_time_s * 1e3:.3f} ms")
        console.print(f"[dim]{row.robot} {escape(row.solver)}: {escape(status)}[/]", highlight=False)

    chosen = PEERS if peers is True else (() if not peers else tuple(peers))
    rows = run_pose_benchmark(robots, solvers, peers=chosen, samples=samples, seed=seed,
                              progress=progress)
    console.print(pose_table(rows, samples))
    if json_file is not None:
        json_file.write_text(json.dumps([r.to_json() for r in rows], indent=2) + "\n")
        console.print(f"wrote {json_file}", highlight=False)
    return rows
