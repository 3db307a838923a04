"""A study file (TOML) -> a checked :class:`Study` -> its cells, each one deterministic task.

A study names robots, solvers with parameter grids, target sets, modes, seeds and repetitions::

    robots = ["scara", "youbot"]       # shipped names or robot files (relative to the study file)
    modes = ["cold", "warm"]
    seeds = [0, 1]
    repetitions = 1                    # optional, default 1
    batch = 64                         # optional: targets per cell (default 64)
    [targets]
    grid = 8                           # the n^3 workspace grid; and/or
    random = 100                       # random reachable positions (FK of random joints within limits)
    csv = "targets.csv"                # and/or a CSV with the header x,y,z [m]
    seed = 0                           # optional: the random set's seed
    [[solvers]]
    name = "ga"
    population_size = [50, 125, 250]   # a list: one setting per value
    mutation_rate = { start = 0.005, stop = 0.02, num = 3 }   # a range: num values, ends included
    elite_fraction = { start = 0.05, stop = 0.15, step = 0.05 }  # or a step (stop included)
    max_generations = 200              # a single value: fixed
    time_limit = 10.0

Its cells (one robot, one solver setting, one batch of targets, one mode, one seed and one
repetition each, with their keys) are expanded by :mod:`dhkit.sweeps.cells`.

Errors name the file, the line, the key and the valid values (``StudyError``).
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from dhkit.errors import DHKitError
from dhkit.tables import read_targets

MODES = ("cold", "warm")
TOP_KEYS = ("name", "description", "robots", "modes", "seeds", "repetitions", "batch", "targets", "solvers")
TARGET_KEYS = ("grid", "random", "csv", "seed")
RANDOM_MAX = 100_000  # random targets per study
SETTINGS_MAX = 10_000  # solver settings per solver entry: a typo in a range should not make a million cells
BATCH_DEFAULT = 64


class StudyError(DHKitError):
    """A study file is malformed: ``file:line: key: message`` with the valid values."""

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None, key: str | None = None):
        self.path, self.line, self.key, self.reason = path, line, key, message
        where = (path or "<study>") + (f":{line}" if line else "")
        super().__init__(f"{where}: " + (f"{key}: " if key else "") + message)


@dataclass(frozen=True)
class SolverSetting:
    """One point of a solver's parameter grid: ``name`` and its parameters (sorted, typed)."""

    name: str
    params: tuple[tuple[str, Any], ...]
    swept: tuple[str, ...]  # the parameters that vary across this entry's grid

    @property
    def spec(self) -> str:
        """As ``--solver`` takes it: ``ga:max_generations=50,population_size=125``."""
        return self.name + (":" + ",".join(f"{k}={v}" for k, v in self.params) if self.params else "")

    def kwargs(self) -> dict[str, Any]:
        return dict(self.params)


@dataclass(frozen=True)
class Study:
    """A checked study file. :func:`dhkit.sweeps.cells.study_cells` expands it (robots are loaded there)."""

    path: Path
    name: str
    robots: tuple[str, ...]
    modes: tuple[str, ...]
    seeds: tuple[int, ...]
    repetitions: int
    batch: int
    targets: dict[str, Any]
    solvers: tuple[SolverSetting, ...]
    text: str = field(repr=False)

    @property
    def swept(self) -> tuple[str, ...]:
        """Every parameter some solver entry varies, in first-seen order."""
        return tuple(dict.fromkeys(k for s in self.solvers for k in s.swept))


# ---- reading ----------------------------------------------------------------------------------------
def key_lines(text: str) -> dict[tuple, int]:
    """Where each key is written: ``("targets", "grid") -> 7``, ``("solvers", 1, "name") -> 12``.

    tomllib gives no positions, so the text is scanned: ``[table]`` and ``[[array]]`` headers set the
    current section, ``key =`` lines are keys within it. Tables and arrays map to their header's line.
    """
    lines: dict[tuple, int] = {}
    section: tuple = ()
    counts: dict[str, int] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if m := re.match(r"^\[\[\s*([A-Za-z0-9_.-]+)\s*\]\]", s):
            counts[m[1]] = counts.get(m[1], -1) + 1
            section = (m[1], counts[m[1]])
            lines.setdefault(section, number)
            lines.setdefault((m[1],), number)
        elif m := re.match(r"^\[\s*([A-Za-z0-9_.-]+)\s*\]", s):
            section = (m[1],)
            lines.setdefault(section, number)
        elif m := re.match(r'^("([^"]*)"|[A-Za-z0-9_-]+)\s*=', s):
            lines.setdefault((*section, m[2] if m[2] is not None else m[1]), number)
    return lines


class _Reader:
    """Raises :class:`StudyError` at the line of a key path."""

    def __init__(self, path: Path, text: str):
        self.path, self.lines = path, key_lines(text)

    def fail(self, where: tuple, message: str):
        line = None
        for n in range(len(where), 0, -1):  # the key's own line, else its table's
            line = self.lines.get(where[:n])
            if line is not None:
                break
        raise StudyError(message, path=str(self.path), line=line, key=_dotted(where) or None)


def _dotted(where: tuple) -> str:
    out = ""
    for part in where:
        out += f"[{part}]" if isinstance(part, int) else (("." if out else "") + part)
    return out


def load_study(path: str | Path) -> Study:
    """Read and check a study file; every error names the file, the line and the key."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise StudyError(f"cannot read the study file: {exc.strerror or exc}", path=str(path)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise StudyError("not UTF-8 text", path=str(path), line=raw[: exc.start].count(b"\n") + 1) from None
    return parse_study(text, path)


def parse_study(text: str, path: str | Path = "<study>") -> Study:
    """A :class:`Study` from TOML text; ``path`` names it in errors and anchors relative file names."""
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        line = int(m[1]) if m else (len(text.splitlines()) if "end of document" in str(exc) else None)
        message = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", str(exc))
        raise StudyError(f"not valid TOML: {message}", path=str(path), line=line) from None
    r = _Reader(path, text)
    for key in data:
        if key not in TOP_KEYS:
            r.fail((key,), f"unknown key; valid: {', '.join(TOP_KEYS)}")
    robots = _robots(r, data, path)
    modes = _strings(r, data, "modes", MODES, default=["cold"])
    seeds = _seeds(r, data)
    repetitions = _int(r, data, ("repetitions",), 1, lo=1, hi=1000)
    batch = _int(r, data, ("batch",), BATCH_DEFAULT, lo=1, hi=100_000)
    targets = _targets(r, data, path)
    solvers = _solvers(r, data, robots)
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        r.fail(("name",), f"must be text; got {name!r}")
    return Study(path=path, name=name, robots=robots, modes=modes, seeds=seeds, repetitions=repetitions,
                 batch=batch, targets=targets, solvers=solvers, text=text)


def _robots(r: _Reader, data: dict, path: Path) -> tuple[str, ...]:
    from dhkit import load_robot, shipped_robots

    robots = data.get("robots")
    valid = f"shipped robots: {', '.join(shipped_robots())}, or a robot XML file (relative to the study file)"
    if not isinstance(robots, list) or not robots or not all(isinstance(x, str) for x in robots):
        r.fail(("robots",), f"must be a non-empty list of robot names; {valid}")
    out = []
    for name in robots:
        source = name
        if name not in shipped_robots():
            candidate = Path(name) if Path(name).is_absolute() else path.parent / name
            if not candidate.is_file():  # the list of what is valid once, not once more from load_robot
                r.fail(("robots",), f"'{name}' is neither a shipped robot nor a file ({candidate}); {valid}")
            source = str(candidate)
        try:
            load_robot(source)
        except DHKitError as exc:  # the robot file's own file:line: field: message
            r.fail(("robots",), f"'{name}': {exc}")
        out.append(source)
    if len(set(out)) != len(out):
        r.fail(("robots",), f"a robot is listed twice: {robots}")
    return tuple(out)


def _strings(r: _Reader, data: dict, key: str, valid: tuple[str, ...], default) -> tuple[str, ...]:
    value = data.get(key, default)
    if not isinstance(value, list) or not value or any(v not in valid for v in value) or len(set(value)) != len(value):
        r.fail((key,), f"must be a list of distinct values from: {', '.join(valid)}; got {value!r}")
    return tuple(value)


def _seeds(r: _Reader, data: dict) -> tuple[int, ...]:
    value = data.get("seeds", [0])
    if isinstance(value, dict):
        value = _range(r, ("seeds",), value)
    if (
        not isinstance(value, list)
        or not value
        or any(isinstance(v, bool) or not isinstance(v, int) or v < 0 or v >= 2**32 for v in value)
        or len(set(value)) != len(value)
    ):
        r.fail(("seeds",), f"must be a list of distinct integers in [0, 2^32) or a range table; got {value!r}")
    return tuple(value)


def _int(r: _Reader, data: dict, where: tuple, default, *, lo: int, hi: int):
    value = data.get(where[-1], default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        r.fail(where, f"must be an integer from {lo} to {hi}; got {value!r}")
    return value


def _targets(r: _Reader, data: dict, path: Path) -> dict[str, Any]:
    from dhkit.reports.grid import GRID_MAX, GRID_MIN

    t = data.get("targets")
    for key in t if isinstance(t, dict) else ():
        if key not in TARGET_KEYS:
            r.fail(("targets", key), f"unknown key; valid: {', '.join(TARGET_KEYS)}")
    if not isinstance(t, dict) or not any(k in t for k in ("grid", "random", "csv")):
        r.fail(("targets",), "a [targets] table with at least one of: grid = n (n^3 workspace grid), "
                             "random = count (random reachable positions), csv = \"file.csv\" (x,y,z [m])")
    out: dict[str, Any] = {}
    if "grid" in t:
        out["grid"] = _int(r, t, ("targets", "grid"), None, lo=GRID_MIN, hi=GRID_MAX)
    if "random" in t:
        out["random"] = _int(r, t, ("targets", "random"), None, lo=1, hi=RANDOM_MAX)
    out["seed"] = _int(r, t, ("targets", "seed"), 0, lo=0, hi=2**32 - 1)
    if "csv" in t:
        if not isinstance(t["csv"], str):
            r.fail(("targets", "csv"), f"must be a file name (text); got {t['csv']!r}")
        csv_path = Path(t["csv"]) if Path(t["csv"]).is_absolute() else path.parent / t["csv"]
        try:
            read_targets(csv_path, pose=False)  # the one reader of target files, its bounds check included
        except DHKitError as exc:
            r.fail(("targets", "csv"), str(exc))
        out["csv"] = str(csv_path)
    return out


def _solvers(r: _Reader, data: dict, robots: tuple[str, ...]) -> tuple[SolverSetting, ...]:
    from dhkit import load_robot
    from dhkit.solvers import available_solvers, make_solver
    from dhkit.solvers.spec import coerce_params, parameter_types

    entries = data.get("solvers")
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        r.fail(("solvers",), "at least one [[solvers]] table with name = one of: " + ", ".join(available_solvers()))
    first = load_robot(robots[0])
    out: list[SolverSetting] = []
    for i, entry in enumerate(entries):
        name = entry.get("name")
        if name not in available_solvers():
            r.fail(("solvers", i, "name"), f"{name!r} is not a solver; valid: {', '.join(available_solvers())}")
        known = parameter_types(name)
        grids: dict[str, list] = {}
        for key, value in entry.items():
            if key == "name":
                continue
            where = ("solvers", i, key)
            if key not in known or key == "seed":
                valid = ", ".join(f"{k} (default {d!r})" for k, (d, _) in known.items() if k != "seed")
                r.fail(where, f"solver '{name}' has no such parameter (seeds come from 'seeds'); valid: {valid}")
            if isinstance(value, dict):
                values = _range(r, where, value)
            else:
                values = value if isinstance(value, list) else [value]
            if not values:
                r.fail(where, "an empty list: give at least one value")
            typed = []
            for v in values:
                try:
                    typed.append(coerce_params(name, {key: v})[key])
                except DHKitError as exc:
                    r.fail(where, f"{exc} (default {known[key][0]!r})")
            if len(set(map(repr, typed))) != len(typed):
                r.fail(where, f"a value is listed twice: {typed}")
            grids[key] = typed
        count = math.prod(len(v) for v in grids.values())
        if count > SETTINGS_MAX:
            r.fail(("solvers", i), f"{count} settings; at most {SETTINGS_MAX} per [[solvers]] entry")
        keys = list(grids)  # the file's order: the first key varies slowest
        swept = tuple(k for k in grids if len(grids[k]) > 1)
        for combo in itertools.product(*(grids[k] for k in keys)):
            params = tuple(sorted(zip(keys, combo)))
            try:
                make_solver(name, first, **dict(params))  # the solver's own range checks, now
            except DHKitError as exc:
                bad = next((k for k in keys if k in str(exc)), None)
                r.fail(("solvers", i, bad) if bad else ("solvers", i), str(exc))
            out.append(SolverSetting(name=name, params=params, swept=swept))
    specs = [s.spec for s in out]
    if len(set(specs)) != len(specs):
        dup = next(s for s in specs if specs.count(s) > 1)
        r.fail(("solvers",), f"the setting {dup} appears twice")
    return tuple(out)


def _range(r: _Reader, where: tuple, table: dict) -> list:
    """``{start, stop, step}`` (stop included when on the step) or ``{start, stop, num}`` (ends included)."""
    valid = "a range is { start = A, stop = B, step = S } or { start = A, stop = B, num = N }"
    keys = set(table)
    if keys not in ({"start", "stop", "step"}, {"start", "stop", "num"}):
        r.fail(where, f"{valid}; got keys {sorted(keys)}")
    start, stop = table["start"], table["stop"]
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in (start, stop)):
        r.fail(where, f"{valid} with numbers; got {table}")
    if "num" in table:
        num = table["num"]
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= SETTINGS_MAX:
            r.fail(where, f"num must be an integer from 1 to {SETTINGS_MAX}; got {num!r}")
        values = np.linspace(start, stop, num).tolist()
        if all(isinstance(v, int) for v in (start, stop)) and all(float(v).is_integer() for v in values):
            values = [int(v) for v in values]
        return [round(v, 12) if isinstance(v, float) else v for v in values]
    step = table["step"]
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not step > 0 or stop < start:
        r.fail(where, f"{valid} with start <= stop and step > 0; got {table}")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > SETTINGS_MAX:
        r.fail(where, f"{count} values; at most {SETTINGS_MAX}")
    if all(isinstance(v, int) for v in (start, stop, step)):
        return [start + k * step for k in range(count)]
    return [round(start + k * step, 12) for k in range(count)]
