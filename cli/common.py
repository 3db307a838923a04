"""What every command shares: consoles, the error boundary, robot lookup, JSON output, tables, output files."""

from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from dhkit.errors import DHKitError
from dhkit.jsonable import jsonable

# soft_wrap: a line printed to a pipe or log stays one line instead of breaking mid-unit; tables get
# 120 columns there (rich's 80 squeezes the D-H tables), the terminal's own width otherwise.
_PIPE_WIDTH = None if sys.stdout.isatty() or os.environ.get("COLUMNS") else 120
console = Console(soft_wrap=True, width=_PIPE_WIDTH)
err_console = Console(stderr=True, soft_wrap=True)


def fail(message: str, code: int = 1) -> None:
    """One red line on stderr and exit code 1: the CLI's way of reporting a user's mistake."""
    # escape: messages quote values such as "[nan, 0.0]" that rich would otherwise take for markup
    err_console.print(f"[bold red]error:[/] {escape(' '.join(str(message).split()))}", highlight=False)
    raise typer.Exit(code)


def errors_to_exit(fn):
    """Decorator: a :class:`DHKitError` or a file-system error becomes one red line and exit 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except DHKitError as exc:
            fail(str(exc))
        except OSError as exc:  # a path the user gave: missing folder, a directory, no permission
            where = exc.filename if exc.filename is not None else ""
            fail(f"{where}: {exc.strerror or exc}" if where else str(exc))

    return wrapper


def load(robot: str):
    """A robot by shipped name or path, with errors turned into one red line (and what dhkit assumed for it,
    e.g. default accelerations at sea, one yellow line each)."""
    import warnings

    from dhkit import load_robot
    from dhkit.errors import DHKitWarning

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DHKitWarning)
            r = load_robot(robot)
    except DHKitError as exc:
        fail(str(exc))
    for w in caught:
        if issubclass(w.category, DHKitWarning):
            err_console.print(f"[bold yellow]warning:[/] {escape(' '.join(str(w.message).split()))}", highlight=False)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return r


SOLVER_HELP = (
    "Mapping solver, optionally with parameters: NAME or NAME:KEY=VALUE,KEY=VALUE (e.g. ga:population_size=60,"
    "refresh=false), the same syntax as ik, bench and the reports. Names: memetic (the default), dls, ga, placo, "
    "placo-best, or a plug-in's."
)


def solver_from_spec(spec: str, robot, **overrides):
    """A solver for ``robot`` from ``NAME[:KEY=VALUE,...]``: the one solver syntax of every command."""
    from dhkit.solvers import make_solver
    from dhkit.solvers.spec import solver_spec

    name, params = solver_spec(spec)
    params.update(overrides)
    return make_solver(name, robot, **params)


def print_json(obj: Any) -> None:
    """JSON to stdout for scripts: SI units, no colour, no wrapping."""
    typer.echo(json.dumps(jsonable(obj), indent=2))


def fmt(values, digits: int = 4) -> str:
    """A compact, aligned list of numbers for tables."""
    tiny = 0.5 * 10.0 ** -digits  # print -1e-16 as 0.000, not -0.000
    vals = [0.0 if abs(v) < tiny else v for v in np.asarray(values, dtype=float).ravel()]
    return "[" + ", ".join(f"{v:.{digits}f}" for v in vals) + "]"


def make_parent(output: Path) -> None:
    """Create the folder of an ``-o FILE`` (as the reports do); one red line when a file stands in the way."""
    for folder in (output.parent, *output.parent.parents):
        if folder.exists():
            if not folder.is_dir():
                fail(f"-o {output}: {folder} is a file, not a folder")
            break
    output.parent.mkdir(parents=True, exist_ok=True)


def print_table(table: Table, *, fit: bool = False) -> None:
    """A table that is never squeezed into broken cells: on a pipe it is printed as wide as it needs.

    ``fit``: a table whose columns may wrap fits the terminal's width (or ``COLUMNS``) instead.
    """
    import os

    from rich.console import Console
    from rich.measure import Measurement

    if console.is_terminal:
        console.print(table)
        return
    if fit and os.environ.get("COLUMNS", "").isdigit():  # the width asked for, even on a pipe
        _columns_console().print(table)
        return
    wide = console.options.update(max_width=10_000)  # measured unclamped
    width = max(console.width, Measurement.get(console, wide, table).maximum)
    # rich clips print(width=) to the console's own width: a console of that width for this table
    Console(file=console.file, width=width, no_color=console.no_color, color_system=None).print(table)


def _columns_console():
    """The console, or one as wide as ``COLUMNS`` says when that is set (read now, not at import)."""
    import os

    from rich.console import Console

    width = os.environ.get("COLUMNS", "")
    if console.is_terminal or not width.isdigit():
        return console
    return Console(file=console.file, width=int(width), no_color=console.no_color, color_system=None)


def check_out_file(path: Path, option: str) -> None:
    """An output file's folder must exist and be writable, and the path not a folder: checked before any work."""
    if path.is_dir():
        fail(f"{option} {path}: is a folder; give a file name")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        fail(f"{option} {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        fail(f"{option} {path}: the folder {folder} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        fail(f"{option} {path}: the file is not writable")
