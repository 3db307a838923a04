"""The one reader of numeric CSV files (scripted input paths, IK target lists): errors say file:line.

A file is UTF-8 text (a byte-order mark, as spreadsheet programs write, is accepted and dropped), a
header row naming the columns, then one row of numbers per line. Blank lines and lines starting with
``#`` are skipped. Every value must be a finite number; each error names the file, the line, the
column and what is valid. Callers check their own columns and ranges through :class:`NumericTable`
so that those errors name the line too. This module knows nothing of robots, control or sockets.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.errors import DHKitError

MAX_TABLE_BYTES = 64 << 20  # a path or a target list is kB to MB; refuse anything absurd before reading
# The largest |coordinate| of a target [m]: 10 km, the bound on every length in a robot file
# (dhkit.model.robotfile.MAX_LENGTH is this value); beyond it no robot reaches and sums of squares lose digits.
MAX_COORDINATE = 1e4


class TableFileError(DHKitError):
    """A CSV file is malformed: the message names the file, the line and the column."""


@dataclass(frozen=True)
class NumericTable:
    """A CSV file's numbers: ``data`` ``(N, k)`` for the ``columns`` (lower-case, as in the header);
    ``lines`` ``(N,)`` holds each row's line number in the file (for messages)."""

    path: str
    columns: tuple[str, ...]
    data: np.ndarray
    lines: tuple[int, ...]
    header_line: int = 1

    def __len__(self) -> int:
        return len(self.lines)

    def has(self, name: str) -> bool:
        return name in self.columns

    def column(self, name: str) -> np.ndarray:
        """One column ``(N,)``."""
        return self.data[:, self.columns.index(name)]

    def where(self, row: int, name: str | None = None) -> str:
        """``file:line`` (and ``: column 'name'``) of row ``row`` (0-based), for messages."""
        return f"{self.path}:{self.lines[row]}" + (f": column '{name}'" if name else "")

    def check_range(self, names: Iterable[str], lo: float, hi: float, what: str) -> None:
        """Refuse the first value of ``names`` outside ``[lo, hi]``, naming its line and column."""
        for name in names:
            col = self.column(name)
            bad = np.flatnonzero((col < lo) | (col > hi))
            if bad.size:
                row = int(bad[0])
                raise TableFileError(f"{self.where(row, name)}: {col[row]:g} is outside [{lo:g}, {hi:g}] ({what})")

    def check_increasing(self, name: str) -> None:
        """Refuse a column that does not strictly increase, naming the first line where it does not."""
        col = self.column(name)
        bad = np.flatnonzero(np.diff(col) <= 0)
        if bad.size:
            row = int(bad[0]) + 1
            raise TableFileError(
                f"{self.where(row, name)}: {col[row]:g} is not after {col[row - 1]:g}; values must increase"
            )


def read_numeric_csv(
    path: str | Path,
    *,
    what: str,
    valid_columns: str,
    min_rows: int = 1,
    is_valid_column=None,
) -> NumericTable:
    """Read a numeric CSV file; every problem raises one :class:`TableFileError` naming the file.

    ``what`` says what the file is ("targets file", "scripted input"); ``valid_columns`` is the text
    listing the valid header (for messages); ``is_valid_column(name)`` refuses unknown columns;
    ``min_rows`` is the fewest data rows that make sense (a path needs two, to go somewhere).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_TABLE_BYTES:
            raise TableFileError(f"{path}: the {what} is {size} bytes; at most {MAX_TABLE_BYTES} are read")
        raw = path.read_bytes()
    except OSError as exc:
        raise TableFileError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")  # -sig: a leading byte-order mark is dropped, not part of a name
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise TableFileError(f"{path}:{line}: not UTF-8 text (the {what} is a CSV file: {valid_columns})") from None
    numbered = [
        (i, line)
        for i, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not numbered:
        raise TableFileError(f"{path}: the {what} is empty; expected a header row ({valid_columns})")
    header_line, header_text = numbered[0]
    header = [h.strip().lower() for h in next(csv.reader([header_text]))]
    for j, name in enumerate(header):
        if not name:
            raise TableFileError(f"{path}:{header_line}: column {j + 1} of the header has no name; {valid_columns}")
        if header.index(name) != j:
            raise TableFileError(f"{path}:{header_line}: column '{name}' appears twice")
        if is_valid_column is not None and not is_valid_column(name):
            raise TableFileError(f"{path}:{header_line}: unknown column '{name}'; {valid_columns}")
    body = numbered[1:]
    if len(body) < min_rows:
        rows = "row" if min_rows == 1 else "rows"
        raise TableFileError(
            f"{path}: {len(body)} data {'row' if len(body) == 1 else 'rows'} after the header; the {what} needs at "
            f"least {min_rows} {rows}"
        )
    data = np.empty((len(body), len(header)))
    for r, (line, row_text) in enumerate(body):
        row = next(csv.reader([row_text]))
        if len(row) != len(header):
            raise TableFileError(
                f"{path}:{line}: {len(row)} values; the header has {len(header)} columns ({', '.join(header)})"
            )
        for j, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                raise TableFileError(f"{path}:{line}: column '{header[j]}': '{cell.strip()}' is not a number") from None
            if not math.isfinite(value):
                raise TableFileError(f"{path}:{line}: column '{header[j]}': '{cell.strip()}' is not finite")
            data[r, j] = value
    return NumericTable(str(path), tuple(header), data, tuple(line for line, _ in body), header_line)


TARGET_COLUMNS = ("x", "y", "z")  # [m]
POSE_COLUMNS = (*TARGET_COLUMNS, "roll", "pitch", "yaw")  # [m], then roll-pitch-yaw [rad]
QUATERNION_COLUMNS = (*TARGET_COLUMNS, "qx", "qy", "qz", "qw")  # [m], then a quaternion, scalar last


def read_targets(path: str | Path, *, pose: bool = True) -> NumericTable:
    """An IK target list: the header ``x,y,z`` [m] or, with ``pose``, ``x,y,z,roll,pitch,yaw`` [m, rad]
    or ``x,y,z,qx,qy,qz,qw`` [m, a quaternion with the scalar last; normalised by the solver].

    The columns of the returned table are :data:`TARGET_COLUMNS`, :data:`POSE_COLUMNS` or
    :data:`QUATERNION_COLUMNS`, in that order; ``table.data[:, :3]`` are the positions. The one reader
    of target files (``dhkit ik --targets``, studies). Every coordinate is within
    :data:`MAX_COORDINATE` and a quaternion is not zero, else the error names the line and column.
    """
    allowed = (*POSE_COLUMNS, *QUATERNION_COLUMNS[3:]) if pose else TARGET_COLUMNS
    valid = ("the header is x,y,z (metres), x,y,z,roll,pitch,yaw (metres, radians) or x,y,z,qx,qy,qz,qw "
             "(metres, a quaternion)" if pose else "the header is x,y,z (metres)")
    table = read_numeric_csv(path, what="targets file", valid_columns=valid, is_valid_column=lambda n: n in allowed)
    if table.columns not in ((TARGET_COLUMNS, POSE_COLUMNS, QUATERNION_COLUMNS) if pose else (TARGET_COLUMNS,)):
        raise TableFileError(f"{path}:{table.header_line}: {valid}, in that order; got '{','.join(table.columns)}'")
    table.check_range(TARGET_COLUMNS, -MAX_COORDINATE, MAX_COORDINATE,
                      f"metres; a target dhkit solves for is within +-{MAX_COORDINATE:g} m, 10 km, the bound on "
                      "every length in a robot file")
    if table.columns == QUATERNION_COLUMNS:
        norms = np.linalg.norm(table.data[:, 3:7], axis=1)
        for row in np.flatnonzero(norms < 1e-9):
            raise TableFileError(f"{table.where(int(row), 'qx')}: the quaternion qx,qy,qz,qw is zero; "
                                 "it needs a non-zero norm")
    return table
