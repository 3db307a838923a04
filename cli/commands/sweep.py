"""``dhkit sweep STUDY.toml``: a study's cells on Dask, resumable, with a progress bar and a report."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from dhkit_cli.common import console, err_console, errors_to_exit, fail, print_json

EXIT_FAILED_CELLS = 3  # some cells raised: the others are stored; a rerun retries the failed ones


def register(app: typer.Typer) -> None:
    @app.command("sweep")
    @errors_to_exit
    def sweep_cmd(
        study_file: Annotated[Path, typer.Argument(help="The study file (TOML; see docs/sweeps.md).", metavar="STUDY")],
        out: Annotated[
            Path | None,
            typer.Option(
                "--out", "-o", help="Output folder (results, report); default reports/sweep/<study name>. A rerun "
                "with the same folder resumes: finished cells are not computed again.",
            ),
        ] = None,
        workers: Annotated[
            int | None,
            typer.Option("--workers", "-w", help="Local Dask worker processes, >= 1 (default: one per core)."),
        ] = None,
        scheduler: Annotated[
            str | None,
            typer.Option(
                "--scheduler", help="Run on an external Dask cluster: its scheduler's address, e.g. tcp://HOST:8786."
            ),
        ] = None,
        json_out: Annotated[
            bool, typer.Option("--json", help="Print cells, computed, cached, failed and results as JSON.")
        ] = False,
    ) -> None:
        """Run a study: robots x solver parameter grids x target sets x modes x seeds, each cell a Dask task.

        Writes cells/<key>.parquet as each cell finishes, then results.parquet, summary.json, heatmaps and a
        self-contained report.html. Exit code 3 when some cells failed (rerun to retry them).
        """
        with _terminate_like_ctrl_c() as signals:
            _sweep(study_file, out, workers, scheduler, json_out, signals)


def _sweep(study_file: Path, out: Path | None, workers: int | None, scheduler: str | None, json_out: bool,
           signals: list[int]) -> None:
    """The body of ``dhkit sweep``."""
    import signal

    from dhkit.sweeps.cells import study_cells
    from dhkit.sweeps.report import write_report
    from dhkit.sweeps.runner import finished_keys, run_study
    from dhkit.sweeps.study import load_study

    if workers is not None and scheduler is not None:
        fail("give --workers or --scheduler, not both (a cluster has the workers its user started)")
    if workers is not None and workers < 1:  # a bad value (exit 1), as grid-report's and bench's --jobs
        fail(f"--workers must be >= 1; got {workers}")
    study = load_study(study_file)
    folder = out if out is not None else Path("reports/sweep") / study.path.stem
    if folder.exists() and not folder.is_dir():
        fail(f"--out: {folder} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"--out: cannot create the folder {folder}: {exc.strerror or exc}")
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("cells · [red]{task.fields[failed]}[/] failed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=err_console,
    )
    with progress:
        task = progress.add_task(escape(study.name), total=None, failed=0)
        started = {"cached": None}

        def report(done: int, total: int, failed: int) -> None:
            if started["cached"] is None:  # the first call: cells already stored; the bar (and ETA) is the rest
                started["cached"] = done
                label = f"{study.name} ({done} of {total} cells stored)" if done else study.name
                progress.update(task, total=total - done, completed=0, description=escape(label))
                return
            progress.update(task, completed=done - started["cached"], failed=failed)

        try:
            outcome = run_study(study, folder, workers=workers, scheduler=scheduler, progress=report)
        except KeyboardInterrupt:
            interrupted = True
        else:
            interrupted = False
    if interrupted:  # the batch-job rule (README): 130 after Ctrl-C, 143 after SIGTERM
        stored = len(finished_keys(folder) & {c.key for c in study_cells(study)})
        err_console.print(f"interrupted: {stored} of {len(study_cells(study))} cells are stored in "
                          f"{escape(str(folder / 'cells'))}; rerun the same command to resume", highlight=False)
        raise typer.Exit(128 + (signals[0] if signals else signal.SIGINT))
    for bad in outcome.damaged:
        err_console.print(f"[yellow]warning:[/] {escape(str(folder / 'cells' / bad['key']))}.parquet could not be "
                          f"read ({escape(bad['error'])}): set aside as .damaged and computed again", highlight=False)
    files = write_report(study, outcome.results, folder, outcome)
    if json_out:
        print_json(dict(outcome.to_json(), report=str(files["html"])))
    else:
        _print_summary(files["summary"], outcome)
    if outcome.failed:
        err_console.print(
            f"[yellow]{outcome.failed} cells failed[/] (listed in {escape(str(folder / 'failures.json'))}); "
            "rerun the same command to retry them",
            highlight=False,
        )
        raise typer.Exit(EXIT_FAILED_CELLS)


@contextmanager
def _terminate_like_ctrl_c():
    """SIGTERM (a batch system, ``kill``) stops a study like Ctrl-C: workers killed, stored cells kept."""
    import signal
    import threading

    received: list[int] = []  # the signal that stopped it, for the exit status

    def interrupt(signum, frame):
        received.append(signum)
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def _print_summary(summary_path: Path, outcome) -> None:
    import json

    from dhkit.reports.units import duration_text
    from dhkit_cli.common import print_table

    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    table = Table(title="Settings ranked by median time to the goal (solves that miss it count as never)",
                  title_justify="left")
    for col in ("setting", "solves", "conv %", "ok %", "to goal", "t50", "over cap %", "iter50"):
        table.add_column(col, justify="left" if col == "setting" else "right", no_wrap=col != "setting")
    for r in summary["ranking"][:15]:
        table.add_row(
            escape(r["setting"]), str(r["solves"]), f"{100 * r['converged']:.0f}", f"{100 * r['success']:.0f}",
            duration_text(r["time_to_goal_median_s"]), duration_text(r["time_median_s"]),
            f"{100 * r['over_cap']:.0f}", f"{r['iterations_median']:g}",
        )  # fmt: skip
    table.caption = (
        "conv: stopped on the solver's goal (GA: 1 % cost); ok: error <= tolerance; over cap: a 100 ms cap would "
        "have stopped it before the goal; iter50: median iterations (GA: generations)"
    )
    table.caption_justify = "left"
    print_table(table)
    console.print(
        f"{outcome.cells} cells: {outcome.computed} computed, {outcome.cached} already stored, {outcome.failed} "
        f"failed · results: [bold]{escape(str(outcome.results))}[/] · report: "
        f"[bold]{escape(str(outcome.out / 'report.html'))}[/]",
        highlight=False,
    )
