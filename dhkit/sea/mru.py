"""The motion reference unit as a sensor: its place on the vessel, rate, latency, heave filter and errors.

An MRU does not hand out the vessel's exact pose. :class:`MRU` turns the true motion of the vessel's
centre of motion into what a unit at ``lever`` (its place in the vessel frame [m], x forward, y to
port, z up) reports, sample by sample at ``rate`` [Hz]:

1. the sensor point's earth position ``p + R(roll, pitch, yaw) lever`` (``R = Rz Ry Rx``) and the
   angles;
2. translations from high-pass double integration: with ``heave_period`` ``T_c`` > 0 [s] each
   translation is ``x - L(x)``, ``L`` the complement of a 2nd-order Butterworth high-pass at
   ``w_c = 2 pi / T_c`` (``H(jw) = -w^2 / (w_c^2 - w^2 + j sqrt2 w_c w)``: the loss at long periods
   and a phase lead of about ``sqrt2 T / T_c`` rad at period ``T``);
3. heave times ``1 + heave_gain``; a slow heave bias ``heave_bias sin(2 pi t / bias_period + phi)``;
4. errors inside the wave band (periods ``band``, 4-20 s): ``heave_error`` [m] on each translation and
   ``angle_error`` [rad] on each angle, each a seeded sum of 24 random sinusoids with that std;
5. white noise per sample: ``heave_noise`` [m] on each translation, ``angle_noise`` [rad] on each angle;
6. the sample valid at ``t`` leaves the unit at ``t + latency`` [s], stamped ``t``.

The unit reports the lever arm it was configured with, ``lever + lever_error`` (a wrong lever arm is
the main cause of heave errors); the consumer turns the sensor point back into the centre of motion.
Velocities are the sensor point's true rates (heave times the gain); dhkit's estimator does not use them.

Presets from vendor data sheets (Kongsberg Seatex MRU 5 / 5+ / E-H): real-time heave "5 cm or 5 %,
whichever is larger", taken as +5 % heave gain, 2 cm band-limited heave error and 2 cm white noise
per sample; roll/pitch 0.02 deg (MRU 5), 0.01 deg (MRU 5+), 0.05 deg (MRU E/H) as band-limited angle
error; 100 Hz output (the units give 100-200 Hz), 20 ms latency, mounted at ``PRESET_LEVER``. The
units' own heave filters are inside the vendor's 5 % (``heave_period=T`` adds a plain high-pass to study
one). ``perfect`` is the simulation's exact pose at the centre of motion, 100 Hz, no delay.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from dhkit.sea.errors import SeaStateError
from dhkit.sea.vessel import VesselState

# the --mru option's help (sea-report, run, view)
CLI_HELP = ("The MRU the plant reports through: a preset (perfect, mru5, mru5plus, mrue), KEY=VALUE,... or "
            "PRESET,KEY=VALUE,...; keys latency [s], rate [Hz], heave_noise [m], angle_noise [deg], heave_gain "
            "[fraction], heave_error [m], angle_error [deg], heave_bias [m], bias_period [s], heave_period [s], "
            "lever / lever_error [m, 'x y z'], band [s, 'lo hi'], seed (docs/reports.md). Default: the exact pose.")
PRESET_LEVER = (5.0, 0.0, 2.0)  # [m] an MRU near midship, in the instrument room below the bridge
BAND_SINES = 24  # sinusoids per band-limited error channel


@dataclass(frozen=True)
class MRUSpec:
    """An MRU's figures in SI (angles [rad]); the CLI's ``KEY=VALUE`` takes angles in degrees."""

    name: str = "custom"
    rate: float = 100.0  # [Hz]
    latency: float = 0.0  # [s]
    heave_noise: float = 0.0  # [m] white, per sample, each translation
    angle_noise: float = 0.0  # [rad] white, per sample, each angle
    heave_gain: float = 0.0  # [-] 0.05: heave reads 5 % large
    heave_error: float = 0.0  # [m] std, band-limited to ``band``, each translation
    angle_error: float = 0.0  # [rad] std, band-limited to ``band``, each angle
    heave_bias: float = 0.0  # [m] amplitude of the slow bias
    bias_period: float = 60.0  # [s]
    heave_period: float = 0.0  # [s] corner period of the heave high-pass; 0: none
    lever: tuple = (0.0, 0.0, 0.0)  # [m] the sensor's place in the vessel frame
    lever_error: tuple = (0.0, 0.0, 0.0)  # [m] reported lever arm less the true one
    band: tuple = (4.0, 20.0)  # [s] shortest and longest period of the band-limited errors
    seed: int = 0

    def __post_init__(self):
        for key, lo, hi in LIMITS:
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                shown = math.degrees(value) if key in DEGREES and isinstance(value, (int, float)) else value
                lo_s, hi_s = (math.degrees(lo), math.degrees(hi)) if key in DEGREES else (lo, hi)
                raise SeaStateError(f"{shown!r} is out of range; valid: {lo_s:g} to {hi_s:g} {UNITS[key]}",
                                    field=f"mru {key}")
        if 0 < self.heave_period < 5.0:
            raise SeaStateError(f"{self.heave_period!r} s would filter the waves; valid: 0 (none) or 5 to 3600 s",
                                field="mru heave_period")
        for key, bound in (("lever", 200.0), ("lever_error", 50.0)):
            vec = getattr(self, key)
            if len(vec) != 3 or not all(math.isfinite(v) and abs(v) <= bound for v in vec):
                raise SeaStateError(f"{vec!r} is not 3 numbers within +-{bound:g} m (x y z)", field=f"mru {key}")
        lo, hi = self.band
        if not (2.0 <= lo < hi <= 100.0):
            raise SeaStateError(f"{self.band!r} is not two periods 2 <= shortest < longest <= 100 s",
                                field="mru band")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise SeaStateError(f"{self.seed!r} is not an integer >= 0", field="mru seed")

    @classmethod
    def parse(cls, text: str) -> MRUSpec:
        """``PRESET``, ``KEY=VALUE,...`` or ``PRESET,KEY=VALUE,...`` (angles in degrees, ``lever=x y z``)."""
        parts = [p.strip() for p in str(text).split(",") if p.strip()]
        if not parts:
            raise SeaStateError(f"empty; give a preset ({', '.join(PRESETS)}) or KEY=VALUE,...", field="mru")
        spec = cls()
        if "=" not in parts[0]:
            name = parts.pop(0).lower()
            if name not in PRESETS:
                raise SeaStateError(f"'{name}' is not a preset; valid: {', '.join(PRESETS)} (or KEY=VALUE,...)",
                                    field="mru")
            spec = PRESETS[name]
        changes: dict = {}
        for part in parts:
            key, _, raw = (s.strip() for s in part.partition("="))
            key = key.lower()
            if not _ or key not in KEYS:
                raise SeaStateError(f"'{part}' is not KEY=VALUE with KEY one of {', '.join(KEYS)}", field="mru")
            changes[key] = _value(key, raw)
        if changes:
            spec = replace(spec, name=spec.name if spec.name == "custom" else f"{spec.name} (modified)", **changes)
        return spec

    def describe(self) -> dict:
        """The model as the report's ``mru`` block: SI, angles in degrees where the key says ``_deg``."""
        out = asdict(self)
        for key in DEGREES:
            out[f"{key}_deg"] = math.degrees(out.pop(key))
        out["lever"], out["lever_error"], out["band"] = list(self.lever), list(self.lever_error), list(self.band)
        return out

    @property
    def reported_lever(self) -> np.ndarray:
        return np.add(self.lever, self.lever_error)


DEGREES = ("angle_noise", "angle_error")
LIMITS = (("rate", 1.0, 1000.0), ("latency", 0.0, 1.0), ("heave_noise", 0.0, 1.0),
          ("angle_noise", 0.0, math.radians(5)), ("heave_gain", -0.5, 0.5), ("heave_error", 0.0, 1.0),
          ("angle_error", 0.0, math.radians(5)), ("heave_bias", 0.0, 1.0), ("bias_period", 1.0, 3600.0),
          ("heave_period", 0.0, 3600.0))
UNITS = {"rate": "Hz", "latency": "s", "heave_noise": "m", "angle_noise": "deg", "heave_gain": "(fraction)",
         "heave_error": "m", "angle_error": "deg", "heave_bias": "m", "bias_period": "s", "heave_period": "s"}
KEYS = tuple(k for k, _, _ in LIMITS) + ("lever", "lever_error", "band", "seed")


def _value(key: str, raw: str):
    if key in ("lever", "lever_error", "band"):
        cells = raw.replace(":", " ").replace(";", " ").split()
        try:
            vec = tuple(float(c) for c in cells)
        except ValueError:
            raise SeaStateError(f"'{raw}' is not numbers, e.g. {key}=5 0 2", field=f"mru {key}") from None
        if len(vec) != (2 if key == "band" else 3):
            raise SeaStateError(f"'{raw}' needs {2 if key == 'band' else 3} numbers, e.g. "
                                f"{'band=4 20' if key == 'band' else key + '=5 0 2'}", field=f"mru {key}")
        return vec
    if key == "seed":
        try:
            return int(raw)
        except ValueError:
            raise SeaStateError(f"'{raw}' is not an integer", field="mru seed") from None
    try:
        value = float(raw)
    except ValueError:
        raise SeaStateError(f"'{raw}' is not a number [{UNITS[key]}]", field=f"mru {key}") from None
    return math.radians(value) if key in DEGREES else value


def _vendor(name: str, angle_deg: float) -> MRUSpec:
    return MRUSpec(name=name, rate=100.0, latency=0.02, heave_noise=0.02, heave_gain=0.05, heave_error=0.02,
                   angle_error=math.radians(angle_deg), lever=PRESET_LEVER)


PRESETS = {
    "perfect": MRUSpec(name="perfect"),
    "mru5": _vendor("mru5", 0.02),  # Kongsberg Seatex MRU 5: heave 5 cm or 5 %, roll/pitch 0.02 deg
    "mru5plus": _vendor("mru5plus", 0.01),  # MRU 5+: roll/pitch 0.01 deg
    "mrue": _vendor("mrue", 0.05),  # MRU E / H: roll/pitch 0.05 deg
}


def rotations(angles: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` ``(n, 3, 3)`` for ``angles`` ``(n, 3)`` [rad]."""
    c, s = np.cos(angles), np.sin(angles)
    cr, sr, cp, sp, cy, sy = c[:, 0], s[:, 0], c[:, 1], s[:, 1], c[:, 2], s[:, 2]
    out = np.empty((angles.shape[0], 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    out[:, 2, 0], out[:, 2, 1], out[:, 2, 2] = -sp, cp * sr, cp * cr
    return out


def angular_velocity(angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """Earth-frame angular velocity ``(n, 3)`` [rad/s] of ``Rz Ry Rx`` from Euler ``rates`` ``(n, 3)``."""
    cp, sp, cy, sy = np.cos(angles[:, 1]), np.sin(angles[:, 1]), np.cos(angles[:, 2]), np.sin(angles[:, 2])
    dr, dp, dy = rates[:, 0], rates[:, 1], rates[:, 2]
    return np.column_stack([cy * cp * dr - sy * dp, sy * cp * dr + cy * dp, -sp * dr + dy])


def sensor_point(pose: np.ndarray, velocity: np.ndarray, lever) -> tuple[np.ndarray, np.ndarray]:
    """Earth position and velocity ``(n, 3)`` of the vessel-frame point ``lever`` for centre-of-motion
    ``pose``/``velocity`` ``(n, 6)``: ``p + R l`` and ``v + w x (R l)`` (rigid body)."""
    arm = rotations(pose[:, 3:]) @ np.asarray(lever, float)
    w = angular_velocity(pose[:, 3:], velocity[:, 3:])
    turn = np.column_stack([w[:, 1] * arm[:, 2] - w[:, 2] * arm[:, 1], w[:, 2] * arm[:, 0] - w[:, 0] * arm[:, 2],
                            w[:, 0] * arm[:, 1] - w[:, 1] * arm[:, 0]])
    return pose[:, :3] + arm, velocity[:, :3] + turn


def centre_of_motion(pose: np.ndarray, lever) -> np.ndarray:
    """The inverse of :func:`sensor_point` on poses ``(n, 6)``: translations less ``R l``."""
    out = np.array(pose, dtype=float)
    out[:, :3] -= rotations(out[:, 3:]) @ np.asarray(lever, float)
    return out


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix (scaling and squaring of a Taylor series)."""
    s = max(0, int(math.ceil(math.log2(max(np.abs(m).sum(axis=1).max(), 1e-12)))) + 1)
    a = m / 2**s
    out, term = np.eye(len(m)), np.eye(len(m))
    for k in range(1, 16):
        term = term @ a / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


class MRU:
    """The sensor: feed it the true centre-of-motion record with :meth:`observe`, take :meth:`output`."""

    def __init__(self, spec: MRUSpec):
        self.spec = spec
        rng = np.random.default_rng(spec.seed)
        lo, hi = 2 * math.pi / spec.band[1], 2 * math.pi / spec.band[0]
        self._w = rng.uniform(lo, hi, (6, BAND_SINES))  # band-limited error: frequencies, phases per channel
        self._phi = rng.uniform(0.0, 2 * math.pi, (6, BAND_SINES))
        std = np.array([spec.heave_error] * 3 + [spec.angle_error] * 3)
        self._amp = std * math.sqrt(2.0 / BAND_SINES)
        self._bias_phase = float(rng.uniform(0.0, 2 * math.pi))
        self._noise_rng = np.random.default_rng([spec.seed, 1])
        self._white = np.array([spec.heave_noise] * 3 + [spec.angle_noise] * 3)
        self._lp = None
        if spec.heave_period > 0:
            wc = 2 * math.pi / spec.heave_period
            a = np.array([[0.0, 1.0], [-wc * wc, -math.sqrt(2) * wc]])
            m = np.zeros((3, 3))
            m[:2, :2], m[1, 2] = a / spec.rate, 1.0 / spec.rate
            e = _expm(m)  # zero-order hold of the low-pass complement, one sample long
            self._lp = (e[:2, :2], e[:2, 2], np.array([wc * wc, math.sqrt(2) * wc]))
        self.reset()

    def reset(self) -> None:
        self._k = 0  # the next sample's index (valid at k / rate)
        self._lp_state = np.zeros((3, 2))  # the low-pass of each translation starts at a zero mean
        self._queue: list[tuple] = []  # (t, pose (6,), velocity (6,)) not yet out of the unit
        self._lever = self.spec.reported_lever
        self.last: VesselState | None = None

    def sample_times(self, until: float) -> np.ndarray:
        """The times [s] of the samples valid up to ``until`` that were not taken yet."""
        last = int(math.floor(until * self.spec.rate + 1e-6))
        return np.arange(self._k, last + 1) / self.spec.rate

    def deterministic(self, t: np.ndarray, pose: np.ndarray, velocity: np.ndarray, *, state=None):
        """What the unit reports without its white noise (and without delay): ``(pose, velocity)`` ``(n, 6)``
        of the sensor point from the true centre-of-motion ``pose``/``velocity`` ``(n, 6)`` at ``t`` ``(n,)``.
        ``state`` ``(3, 2)``: the heave filter's state, changed in place (None: a fresh filter)."""
        spec = self.spec
        p, v = sensor_point(pose, velocity, spec.lever)
        if self._lp is not None:
            ad, bd, c = self._lp
            x = np.zeros((3, 2)) if state is None else state
            low = np.empty_like(p)
            for i in range(p.shape[0]):
                low[i] = x @ c
                x[:] = x @ ad.T + np.outer(p[i], bd)
            p = p - low
        out, vel = np.concatenate([p, pose[:, 3:]], axis=1), np.concatenate([v, velocity[:, 3:]], axis=1)
        out[:, 2] *= 1.0 + spec.heave_gain
        vel[:, 2] *= 1.0 + spec.heave_gain
        if np.any(self._amp > 0):
            out += np.einsum("c,nck->nc", self._amp, np.cos(t[:, None, None] * self._w + self._phi))
        if spec.heave_bias > 0:
            out[:, 2] += spec.heave_bias * np.sin(2 * math.pi * t / spec.bias_period + self._bias_phase)
        return out, vel

    def observe(self, t: np.ndarray, pose: np.ndarray, velocity: np.ndarray) -> None:
        """The true centre-of-motion ``pose``/``velocity`` ``(n, 6)`` at the :meth:`sample_times` ``t``."""
        if t.size == 0:
            return
        out, vel = self.deterministic(t, pose, velocity, state=self._lp_state)
        if np.any(self._white > 0):
            out = out + self._noise_rng.standard_normal(out.shape) * self._white
        self._queue.extend(zip(t.tolist(), out, vel))
        self._k += t.size

    def output(self, now: float) -> list[VesselState]:
        """The samples that have left the unit by ``now`` [s] (valid at ``t <= now - latency``), in order,
        each stamped with its validity time ``t`` and its ``latency``, the age it has ``now``."""
        cut = now - self.spec.latency + 1e-9
        n = 0
        while n < len(self._queue) and self._queue[n][0] <= cut:
            n += 1
        ready, self._queue = self._queue[:n], self._queue[n:]
        lever = self._lever
        out = [VesselState(t, p, v, latency=max(0.0, now - t), lever=lever) for t, p, v in ready]
        if out:
            self.last = out[-1]
        return out
