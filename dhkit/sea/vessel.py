"""Vessel motion in six degrees of freedom: RAO tables applied to a wave record, or a replayed MRU log.

Degrees of freedom, always in this order: surge, sway, heave [m] (x forward, y to port, z up, at the
vessel's centre of motion) and roll, pitch, yaw [rad] (the vessel's rotation is
``Rz(yaw) Ry(pitch) Rx(roll)``: positive roll turns y towards z, port side up; positive pitch turns
x towards -z, bow down).

An RAO is complex per frequency, heading and dof: with the wave elevation at the centre of motion
``eta = a cos(w t + phi)``, the motion is ``x_j = |H_j| a cos(w t + phi + arg H_j)``.

RAO CSV (the shipped default is written in the same format; ``docs/robot-format.md`` has the table)::

    heading_deg,period_s,surge_amp,surge_phase,sway_amp,sway_phase,heave_amp,heave_phase,
    roll_amp,roll_phase,pitch_amp,pitch_phase,yaw_amp,yaw_phase

amplitudes in m/m (surge, sway, heave) and deg/m (roll, pitch, yaw), phases in degrees; headings from
0 (following seas) to 180 (head seas) on one grid of periods. Headings beyond 180 mirror the table
(sway, roll and yaw change sign). Frequencies below the table use its longest period, above it zero.

MRU log CSV: ``t,surge,sway,heave,roll,pitch,yaw`` in s, m and degrees, times increasing.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from dhkit.sea.errors import SeaStateError
from dhkit.sea.spectrum import SeaState, WaveComponents, jonswap, spreading_angles

DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
ROTATIONS = np.array([False, False, False, True, True, True])
MIRROR = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])  # heading beta -> -beta
RAO_COLUMNS = ("heading_deg", "period_s") + tuple(f"{d}_{k}" for d in DOFS for k in ("amp", "phase"))
LOG_COLUMNS = ("t",) + DOFS
DEFAULT_RAO = "rao_default_90m.csv"  # the box-hull model (box_hull_rao), the default the compensation was tuned on
BEM_RAO = "rao_bem_90m.csv"  # Capytaine's BEM table of the same hull (dhkit rao), selectable: --rao bem
G = 9.81  # [m/s^2]


@dataclass(frozen=True)
class RAOTable:
    """Complex RAOs ``(H, F, 6)`` on ``headings`` ``(H,)`` [rad, 0..pi] and ``omega`` ``(F,)`` [rad/s],
    increasing; translations in m/m, rotations in rad/m. ``source`` says where the numbers come from."""

    headings: np.ndarray
    omega: np.ndarray
    rao: np.ndarray
    source: str

    def at(self, omega, heading: float) -> np.ndarray:
        """Complex RAOs ``(N, 6)`` at ``omega`` ``(N,)`` [rad/s] for waves travelling at ``heading`` [rad]."""
        beta = math.remainder(heading, 2 * math.pi)  # (-pi, pi]
        sign = MIRROR if beta < 0 else np.ones(6)
        beta = abs(beta)
        hi = int(np.clip(np.searchsorted(self.headings, beta), 1, len(self.headings) - 1))
        lo = hi - 1
        span = self.headings[hi] - self.headings[lo]
        f = 0.0 if span == 0 else float(np.clip((beta - self.headings[lo]) / span, 0.0, 1.0))
        table = (1 - f) * self.rao[lo] + f * self.rao[hi]  # (F, 6)
        w = np.asarray(omega, dtype=float)
        out = np.empty((w.size, 6), dtype=complex)
        for j in range(6):
            re = np.interp(w, self.omega, table[:, j].real, right=0.0)
            im = np.interp(w, self.omega, table[:, j].imag, right=0.0)
            out[:, j] = re + 1j * im
        return out * sign

    def at_directions(self, omega, directions) -> np.ndarray:
        """Complex RAOs ``(N, 6)``, component ``i`` at ``omega[i]`` [rad/s] travelling to ``directions[i]`` [rad]."""
        w = np.asarray(omega, dtype=float)
        beta = np.pi - np.remainder(np.pi - np.asarray(directions, dtype=float), 2 * np.pi)  # (-pi, pi] as at()
        sign = np.where((beta < 0)[:, None], MIRROR[None, :], 1.0)
        beta = np.abs(beta)
        hi = np.clip(np.searchsorted(self.headings, beta), 1, len(self.headings) - 1)
        lo = hi - 1
        span = self.headings[hi] - self.headings[lo]
        f = np.clip(np.divide(beta - self.headings[lo], span, out=np.zeros_like(beta), where=span > 0), 0.0, 1.0)
        rows = np.empty((len(self.headings), w.size, 6), dtype=complex)  # every heading at every omega
        for h in range(len(self.headings)):
            for j in range(6):
                rows[h, :, j] = (np.interp(w, self.omega, self.rao[h, :, j].real, right=0.0)
                                 + 1j * np.interp(w, self.omega, self.rao[h, :, j].imag, right=0.0))
        n = np.arange(w.size)
        return ((1 - f)[:, None] * rows[lo, n] + f[:, None] * rows[hi, n]) * sign


# ---- the shipped default: a box-hull first-order model ------------------------------------------
@dataclass(frozen=True)
class BoxHull:
    """A ~90 m offshore vessel as a box hull: main dimensions [m], natural periods [s], damping ratios."""

    length: float = 90.0
    beam: float = 20.0
    draft: float = 6.5
    heave_period: float = 7.0
    heave_damping: float = 0.20
    pitch_period: float = 6.5
    pitch_damping: float = 0.20
    roll_period: float = 11.0
    roll_damping: float = 0.07


BOX_HULL_SOURCE = (
    "dhkit box-hull model (dhkit.sea.vessel.box_hull_rao): a 90 m x 20 m x 6.5 m draft hull, the "
    "Froude-Krylov excitation of a long-crested deep-water wave averaged over the waterplane (length and "
    "beam cancellation sin(u)/u and 3(sin u - u cos u)/u^3) with the Smith depth factor exp(-k T), and a "
    "single-dof resonance per motion (heave 7.0 s/20 %, pitch 6.5 s/20 %, roll 11.0 s/7 % of critical; "
    "surge, sway and yaw follow the water particles). Natural periods and damping typical of 80-100 m "
    "platform supply / construction vessels (heave and pitch 6-8 s, roll 10-14 s). A first-order "
    "stand-in with the right shape and magnitude, not a strip-theory or panel-code result: give your "
    "vessel's own RAOs as CSV for real work."
)


def _sinc(x):
    return np.sinc(np.asarray(x) / np.pi)  # sin(x)/x


def _slope_factor(x):
    """``3 (sin x - x cos x) / x^3``: the best-fit rigid rotation of a wave over a length, 1 at x = 0."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 1e-3
    xs = np.where(small, 1.0, x)
    return np.where(small, 1.0 - x**2 / 10.0, 3.0 * (np.sin(xs) - xs * np.cos(xs)) / xs**3)


def box_hull_rao(hull: BoxHull | None = None, headings_deg=None, periods=None) -> RAOTable:
    """The default RAO table (see :data:`BOX_HULL_SOURCE` for the model and its parameters)."""
    hull = hull or BoxHull()
    headings_deg = np.arange(0.0, 181.0, 15.0) if headings_deg is None else np.asarray(headings_deg, float)
    periods = np.arange(25.0, 2.99, -0.5) if periods is None else np.asarray(periods, float)
    w = 2 * np.pi / periods
    k = w**2 / G
    rao = np.empty((headings_deg.size, w.size, 6), dtype=complex)

    def resonance(period, zeta):
        r = w * period / (2 * np.pi)
        return 1.0 / (1.0 - r**2 + 2j * zeta * r)

    for h, beta in enumerate(np.radians(headings_deg)):
        c, s = math.cos(beta), math.sin(beta)
        u, v = k * c * hull.length / 2, k * s * hull.beam / 2
        smith = np.exp(-k * hull.draft)
        particle = (1 - smith) / (k * hull.draft)  # horizontal particle motion averaged over the draft
        rao[h, :, 0] = c * particle * _sinc(u) * _sinc(v) * -1j
        rao[h, :, 1] = s * particle * _sinc(u) * _sinc(v) * -1j
        rao[h, :, 2] = smith * _sinc(u) * _sinc(v) * resonance(hull.heave_period, hull.heave_damping)
        rao[h, :, 3] = (k * s * _slope_factor(v) * _sinc(u) * smith * -1j
                        * resonance(hull.roll_period, hull.roll_damping))
        rao[h, :, 4] = (k * c * _slope_factor(u) * _sinc(v) * smith * 1j
                        * resonance(hull.pitch_period, hull.pitch_damping))
        rao[h, :, 5] = -k * c * s * particle * _slope_factor(u) * _sinc(v)
    order = np.argsort(w)
    return RAOTable(np.radians(headings_deg), w[order], rao[:, order], BOX_HULL_SOURCE)


def rao_to_csv(table: RAOTable) -> str:
    """The table in the RAO CSV format (the shipped file is ``rao_to_csv(box_hull_rao())``)."""
    out = io.StringIO()
    out.write("# " + table.source + "\n")
    out.write(",".join(RAO_COLUMNS) + "\n")
    for h, beta in enumerate(table.headings):
        for f in np.argsort(-table.omega):  # longest period first, as a datasheet lists them
            row = [f"{math.degrees(beta):.6g}", f"{2 * math.pi / table.omega[f]:.6g}"]
            for j in range(6):
                z = table.rao[h, f, j]
                amp = abs(z) * (180 / math.pi if ROTATIONS[j] else 1.0)
                row += [f"{amp:.6g}", f"{math.degrees(np.angle(z)):.6g}"]
            out.write(",".join(row) + "\n")
    return out.getvalue()


def _rows(text: str, path: str, columns: tuple[str, ...]):
    """``(line, {column: float})`` for each data row; comments (#) and blank lines skipped."""
    lines = text.splitlines()
    header_at = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    if header_at is None:
        raise SeaStateError("the file is empty; expected a header: " + ",".join(columns), path=path)
    header = [c.strip() for c in next(csv.reader([lines[header_at]]))]
    missing = [c for c in columns if c not in header]
    if missing:
        raise SeaStateError(f"missing column '{missing[0]}'; expected: {','.join(columns)}", path=path,
                            line=header_at + 1, field=missing[0])
    index = {c: header.index(c) for c in columns}
    for i in range(header_at + 1, len(lines)):
        raw = lines[i]
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in next(csv.reader([raw]))]
        row = {}
        for c, at in index.items():
            if at >= len(cells):
                raise SeaStateError(f"row has {len(cells)} cells; the header has {len(header)}", path=path,
                                    line=i + 1, field=c)
            try:
                value = float(cells[at])
            except ValueError:
                raise SeaStateError(f"'{cells[at]}' is not a number", path=path, line=i + 1, field=c) from None
            if not math.isfinite(value):
                raise SeaStateError(f"'{cells[at]}' is not a finite number", path=path, line=i + 1,
                                    field=c) from None
            row[c] = value
        yield i + 1, row


def _read_text(path: str | Path) -> str:
    try:
        p = Path(path)
        if p.stat().st_size > 64 << 20:
            raise SeaStateError("file is larger than 64 MiB", path=str(path))
        return p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SeaStateError(f"cannot read: {exc.strerror}", path=str(path)) from None
    except UnicodeDecodeError:
        raise SeaStateError("not a UTF-8 text file", path=str(path)) from None


def parse_rao_csv(text: str, path: str = "<rao>") -> RAOTable:
    """An :class:`RAOTable` from RAO CSV text (format in the module docstring)."""
    grid: dict[float, dict[float, np.ndarray]] = {}
    for line, row in _rows(text, path, RAO_COLUMNS):
        heading, period = row["heading_deg"], row["period_s"]
        if not 0.0 <= heading <= 180.0:
            raise SeaStateError(f"{heading:g} is outside 0..180 deg (larger headings mirror the table)",
                                path=path, line=line, field="heading_deg")
        if period <= 0:
            raise SeaStateError(f"{period:g} is not a positive period [s]", path=path, line=line, field="period_s")
        values = np.empty(6, dtype=complex)
        for j, d in enumerate(DOFS):
            amp = row[f"{d}_amp"]
            if amp < 0:
                raise SeaStateError(f"{amp:g} is a negative amplitude", path=path, line=line, field=f"{d}_amp")
            amp *= math.pi / 180 if ROTATIONS[j] else 1.0
            values[j] = amp * np.exp(1j * math.radians(row[f"{d}_phase"]))
        cell = grid.setdefault(heading, {})
        if period in cell:
            raise SeaStateError(f"heading {heading:g} deg, period {period:g} s appears twice", path=path,
                                line=line, field="period_s")
        cell[period] = values
    if not grid:
        raise SeaStateError("no data rows", path=path)
    headings = sorted(grid)
    periods = sorted(grid[headings[0]])
    for h in headings:
        if sorted(grid[h]) != periods:
            raise SeaStateError(f"heading {h:g} deg does not list the same periods as heading {headings[0]:g} deg",
                                path=path, field="period_s")
    if len(periods) < 2:
        raise SeaStateError("need at least two periods per heading", path=path, field="period_s")
    omega = 2 * np.pi / np.array(periods)
    order = np.argsort(omega)
    rao = np.array([[grid[h][periods[f]] for f in order] for h in headings])
    first = text.lstrip().splitlines()[0] if text.strip() else ""
    source = first.lstrip("# ").strip() if first.startswith("#") else f"user RAO table {path}"
    return RAOTable(np.radians(headings), omega[order], rao, source)


def read_rao_csv(path: str | Path) -> RAOTable:
    return parse_rao_csv(_read_text(path), str(path))


def default_rao() -> RAOTable:
    """The default RAO table of the ~90 m offshore vessel: the box-hull model (:func:`box_hull_rao`)."""
    ref = resources.files("dhkit.sea") / DEFAULT_RAO
    return parse_rao_csv(ref.read_text(encoding="utf-8"), f"dhkit/sea/{DEFAULT_RAO}")


def bem_rao() -> RAOTable:
    """The shipped BEM table of the same hull (Capytaine via ``dhkit rao``; ``--rao bem``). Not yet the default:
    the compensation's authority was tuned on the box model and loses hook-z efficiency on this table."""
    ref = resources.files("dhkit.sea") / BEM_RAO
    return parse_rao_csv(ref.read_text(encoding="utf-8"), f"dhkit/sea/{BEM_RAO}")


def named_rao(text: str) -> RAOTable:
    """``box`` (the default box-hull model), ``bem`` (the shipped BEM table) or a path to an RAO CSV."""
    if str(text) == "box":
        return box_hull_rao()
    if str(text) == "bem":
        return bem_rao()
    return read_rao_csv(text)


@dataclass(frozen=True)
class VesselState:
    """The vessel as an MRU reports it (the protocol's ``vessel`` message).

    ``pose`` ``(6,)``: surge, sway, heave [m], roll, pitch, yaw [rad] of the vessel frame in the earth
    frame (rotation Rz(yaw) Ry(pitch) Rx(roll)); ``velocity`` ``(6,)`` their time derivatives
    [m/s, rad/s]; ``t`` [s] the time of the measurement. ``latency`` [s]: how old the measurement was when
    it was handed over (0: it is the pose now); ``lever`` ``(3,)`` [m]: the vessel-frame point whose
    position ``pose[:3]`` is (an MRU's place, :mod:`dhkit.sea.mru`; None: the centre of motion)."""

    t: float
    pose: np.ndarray
    velocity: np.ndarray
    latency: float = 0.0
    lever: np.ndarray | None = None


# ---- motion ----------------------------------------------------------------------------------
class VesselMotion:
    """Six-dof motion from wave components and an RAO table: ``at(t)`` -> pose, velocity, acceleration."""

    def __init__(self, waves: WaveComponents, rao: RAOTable | None = None):
        self.waves = waves
        self.rao = rao or default_rao()
        if waves.direction is None:
            h = self.rao.at(waves.omega, waves.sea.heading)  # (N, 6)
        else:  # short-crested: each component from its own direction
            h = self.rao.at_directions(waves.omega, waves.direction)
        self._r = h * (waves.amplitude * np.exp(1j * waves.phase))[:, None]  # complex amplitude per component
        self._w = waves.omega
        # Re(e^{iwt} c) = cos(wt) Re c - sin(wt) Im c, for pose, velocity (c iw) and acceleration (-c w^2):
        # one real (2N, 18) product per call instead of three complex ones
        w = self._w[:, None]
        c = np.concatenate([self._r, 1j * w * self._r, -(w**2) * self._r], axis=1)  # (N, 18)
        self._stack = np.concatenate([c.real, -c.imag], axis=0)

    @property
    def sea(self) -> SeaState:
        return self.waves.sea

    def at(self, t: float):
        """``(pose, velocity, acceleration)``, each ``(6,)`` in SI (surge..yaw), at time ``t`` [s]."""
        t = float(t)
        e = self._phasor(t)
        out = np.concatenate([e.real, e.imag]) @ self._stack
        return out[:6], out[6:12], out[12:]

    def _phasor(self, t: float) -> np.ndarray:
        """``exp(i w t)`` ``(N,)``; a plant asks at evenly spaced times, so one complex rotation per call
        replaces 2N trigonometric functions (re-anchored every 1000 calls against rounding drift)."""
        last = getattr(self, "_last", None)
        if last is not None:
            t0, e0, step, h, count = last
            if count < 1000 and h is not None and abs(t - t0 - h) < 1e-12 * max(1.0, abs(t)):
                e = e0 * step
                self._last = (t, e, step, h, count + 1)
                return e
            if count < 1000 and t > t0:
                h = t - t0
                step = np.exp(1j * self._w * h)
                e = e0 * step
                self._last = (t, e, step, h, count + 1)
                return e
        e = np.exp(1j * self._w * t)
        self._last = (t, e, None, None, 0)
        return e

    def predicted_std(self) -> np.ndarray:
        """Standard deviation ``(6,)`` each dof should have: ``sqrt(int int S(w) D(theta) |H(w, theta)|^2 dw dtheta)``
        (fine quadrature; ``D`` the cos-2s spreading of a short-crested sea, a single direction otherwise)."""
        sea = self.sea
        w = np.linspace(0.05, 6.0 * sea.wp, 20000)
        spectrum = jonswap(w, sea)[:, None]
        if sea.spreading is None:
            return np.sqrt(np.trapezoid(spectrum * np.abs(self.rao.at(w, sea.heading)) ** 2, w, axis=0))
        directions = sea.heading + spreading_angles(sea.spreading, (np.arange(90) + 0.5) / 90)  # equal weights
        beta = np.abs(np.pi - np.remainder(np.pi - directions, 2 * np.pi))  # |H| is the same mirrored
        rows = np.array([self.rao.at(w, h) for h in self.rao.headings])  # (H, W, 6): every table heading
        hi = np.clip(np.searchsorted(self.rao.headings, beta), 1, len(self.rao.headings) - 1)
        span = self.rao.headings[hi] - self.rao.headings[hi - 1]
        frac = np.clip(np.divide(beta - self.rao.headings[hi - 1], span, out=np.zeros_like(beta), where=span > 0), 0, 1)
        var = np.zeros(6)
        for lo, f in zip(hi - 1, frac):
            h = (1 - f) * rows[lo] + f * rows[lo + 1]
            var += np.trapezoid(spectrum * np.abs(h) ** 2, w, axis=0) / directions.size
        return np.sqrt(var)


class MotionLog:
    """A recorded MRU log replayed: linear in pose, velocity and acceleration from the samples.

    Before the first sample and after the last, the vessel holds that pose at rest (a log is never
    extrapolated)."""

    def __init__(self, t: np.ndarray, pose: np.ndarray, source: str = "<log>"):
        self.t, self.pose, self.source = np.asarray(t, float), np.asarray(pose, float), source
        self.velocity = np.gradient(self.pose, self.t, axis=0)
        self.acceleration = np.gradient(self.velocity, self.t, axis=0)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def at(self, t: float):
        t = float(t) + self.t[0]  # the plant's time 0 is the log's first sample
        inside = self.t[0] <= t <= self.t[-1]
        pose = np.array([np.interp(t, self.t, self.pose[:, j]) for j in range(6)])
        if not inside:
            return pose, np.zeros(6), np.zeros(6)
        vel = np.array([np.interp(t, self.t, self.velocity[:, j]) for j in range(6)])
        acc = np.array([np.interp(t, self.t, self.acceleration[:, j]) for j in range(6)])
        return pose, vel, acc


def parse_mru_log(text: str, path: str = "<log>") -> MotionLog:
    """A :class:`MotionLog` from MRU log CSV text (``t,surge,sway,heave,roll,pitch,yaw``; s, m, deg)."""
    times, poses, last = [], [], None
    for line, row in _rows(text, path, LOG_COLUMNS):
        if last is not None and row["t"] <= last:
            raise SeaStateError(f"time {row['t']:g} s does not increase (previous {last:g} s)", path=path,
                                line=line, field="t")
        last = row["t"]
        times.append(row["t"])
        pose = [row[d] for d in DOFS]
        poses.append([v * (math.pi / 180 if rot else 1.0) for v, rot in zip(pose, ROTATIONS)])
    if len(times) < 2:
        raise SeaStateError("a log needs at least two samples", path=path)
    return MotionLog(np.array(times), np.array(poses), path)


def read_mru_log(path: str | Path) -> MotionLog:
    return parse_mru_log(_read_text(path), str(path))
