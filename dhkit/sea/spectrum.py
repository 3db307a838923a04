"""Sea states: the JONSWAP spectrum and seeded irregular wave records made of its components.

The JONSWAP formula is a few lines (DNV-RP-C205, 2021, section 3.5.5), so it lives here rather than
behind a spectrum library: ``wavespectra`` brings xarray, dask-style datasets and directional spectra
that a single parametric 1-D spectrum does not need, for ten lines of numpy::

    S(w) = A_g * 5/16 * Hs^2 * wp^4 * w^-5 * exp(-5/4 (w/wp)^-4) * gamma^exp(-(w - wp)^2 / (2 sigma^2 wp^2))
    A_g = 1 - 0.287 ln(gamma),  sigma = 0.07 for w <= wp else 0.09,  wp = 2 pi / Tp

``S`` [m^2 s/rad] is a one-sided spectrum of the wave elevation; its zeroth moment is about
``Hs^2 / 16`` (exactly so for ``gamma = 1``, within ~1 % for ``1 <= gamma <= 7``).
A record is ``eta(t) = sum_i a_i cos(w_i t + phi_i)``, ``a_i = sqrt(2 S(w_i) dw)``, with seeded random
phases and frequencies jittered inside equal bins so that the record does not repeat.

Short-crested seas (``SeaState(..., spreading=s)``): each component travels in its own direction
``theta_i``, drawn (seeded) from the cos-2s distribution around the mean heading ``theta_0``
(Longuet-Higgins et al. 1963; DNV-RP-C205 3.5.8.6)::

    D(theta) = C(s) cos^(2s)((theta - theta_0) / 2),  C(s) = 2^(2s-1) Gamma(s+1)^2 / (pi Gamma(2s+1))

one direction per frequency (the single-direction-per-frequency method: the record keeps its variance
exactly and no two components lock in phase). Its mean resultant length is ``E[cos(theta - theta_0)]
= s / (s + 1)``, the circular spread ``sqrt(2 / (s + 1))`` [rad]; s -> infinity is long-crested. Wind
seas have s of about 2 to 10, swell 15 and more. The elevation away from the centre of motion is
``eta(x, y, t) = sum_i a_i cos(w_i t + phi_i - k_i (x cos theta_i + y sin theta_i))``, ``k_i = w_i^2 / g``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dhkit.sea.errors import SeaStateError

DEFAULT_COMPONENTS = 400
G = 9.81  # [m/s^2]
MAX_SPREADING = 1000.0  # cos-2s exponents above this are long-crested to within 2.6 deg (circular spread)
OMEGA_RANGE = (0.5, 3.5)  # in units of wp: the spectrum outside holds < 0.5 % of the energy


@dataclass(frozen=True)
class SeaState:
    """A sea state: ``hs`` [m], ``tp`` [s], JONSWAP ``gamma`` [-] and ``heading`` [rad], the (mean)
    direction the waves travel to, relative to the vessel x axis (0: following seas, pi: head seas,
    pi/2: waves travelling to port, i.e. coming from starboard). ``spreading``: the cos-2s exponent
    ``s`` of a short-crested sea (module docstring); ``None`` (or infinity) is long-crested."""

    hs: float
    tp: float
    gamma: float = 3.3
    heading: float = math.radians(150.0)  # waves 30 deg off the bow: a usual DP heading for crane work
    spreading: float | None = None

    def __post_init__(self):
        checks = (("hs", self.hs, 0.0, 20.0, "m"), ("tp", self.tp, 2.0, 30.0, "s"),
                  ("gamma", self.gamma, 1.0, 10.0, "(JONSWAP peak factor)"))
        for name, value, lo, hi, unit in checks:
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                raise SeaStateError(f"{value!r} is out of range; valid: {lo} to {hi} {unit}", field=name)
        if not (isinstance(self.heading, (int, float)) and math.isfinite(self.heading)):
            raise SeaStateError(f"{self.heading!r} is not a finite angle [rad]", field="heading")
        if self.spreading is not None:
            if not (isinstance(self.spreading, (int, float)) and self.spreading > 0 and not math.isnan(self.spreading)):
                raise SeaStateError(f"{self.spreading!r} is not a cos-2s exponent; valid: s > 0 (e.g. 4), or none "
                                    "for long-crested seas", field="spreading")
            if self.spreading > MAX_SPREADING:  # infinity included: long-crested
                object.__setattr__(self, "spreading", None)
        steepness = 2.0 * math.pi * self.hs / (9.81 * self.tp**2)  # Hs / Lp, deep water
        if steepness > 1.0 / 15.0:  # DNV-RP-C205 3.5.5.4: sea states steeper than 1/15 do not occur
            raise SeaStateError(f"hs={self.hs} m with tp={self.tp} s is steeper (Hs/Lp = {steepness:.3f}) than "
                                "real seas (1/15); raise tp or lower hs", field="hs")

    @classmethod
    def parse(cls, text: str) -> SeaState:
        """``"hs=2.5,tp=9[,gamma=3.3][,heading=180][,spread=4]"`` (heading in degrees, spread the cos-2s
        exponent) as a :class:`SeaState`."""
        values: dict[str, float] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, raw = part.partition("=")
            key = key.strip().lower()
            if not sep or key not in ("hs", "tp", "gamma", "heading", "spread"):
                raise SeaStateError(f"'{part}' is not key=value with key hs, tp, gamma, heading or spread", field="sea")
            try:
                values[key] = float(raw)
            except ValueError:
                raise SeaStateError(f"'{raw.strip()}' is not a number", field=key) from None
        for key in ("hs", "tp"):
            if key not in values:
                raise SeaStateError(f"missing {key}; e.g. hs=2.5,tp=9", field="sea")
        heading = math.radians(values.pop("heading", 150.0))
        spreading = values.pop("spread", None)
        return cls(heading=heading, spreading=spreading, **values)

    @property
    def wp(self) -> float:
        """Peak angular frequency [rad/s]."""
        return 2.0 * math.pi / self.tp


def jonswap(omega, sea: SeaState) -> np.ndarray:
    """JONSWAP spectral density ``S(omega)`` [m^2 s/rad] at angular frequencies ``omega`` [rad/s]."""
    w = np.asarray(omega, dtype=float)
    wp, gamma = sea.wp, sea.gamma
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        sigma = np.where(w <= wp, 0.07, 0.09)
        pm = 5.0 / 16.0 * sea.hs**2 * wp**4 * w**-5.0 * np.exp(-1.25 * (w / wp) ** -4.0)
        peak = gamma ** np.exp(-((w - wp) ** 2) / (2.0 * sigma**2 * wp**2))
        s = (1.0 - 0.287 * math.log(gamma)) * pm * peak
    return np.where(w > 0, np.nan_to_num(s), 0.0)


@dataclass(frozen=True)
class WaveComponents:
    """The record's components, all ``(N,)``: ``omega`` [rad/s], ``amplitude`` [m], ``phase`` [rad] and
    ``direction`` [rad], where each travels to (``None``: all at ``sea.heading``, long-crested)."""

    sea: SeaState
    omega: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    seed: int
    direction: np.ndarray | None = None

    @property
    def directions(self) -> np.ndarray:
        """Each component's direction of travel ``(N,)`` [rad]."""
        return np.full(self.omega.shape, self.sea.heading) if self.direction is None else self.direction

    def elevation(self, t) -> np.ndarray:
        """Wave elevation [m] at the vessel's centre of motion at times ``t`` [s] (any shape)."""
        t = np.asarray(t, dtype=float)
        return np.cos(np.multiply.outer(t, self.omega) + self.phase) @ self.amplitude

    def surface(self, t: float, x, y) -> np.ndarray:
        """Wave elevation [m] at time ``t`` [s] at points ``x``, ``y`` [m] (same shape; the vessel's calm
        frame: x forward, y to port, the origin at the centre of motion)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        d = self.directions
        k = self.omega**2 / G
        along = np.multiply.outer(x, k * np.cos(d)) + np.multiply.outer(y, k * np.sin(d))
        return np.cos(self.omega * float(t) + self.phase - along) @ self.amplitude


def spreading_angles(s: float, u) -> np.ndarray:
    """The cos-2s distribution's angles [rad] (relative to the mean, in (-pi, pi)) at quantiles ``u`` in [0, 1)."""
    grid = np.linspace(-math.pi, math.pi, 8193)
    # log-density: cos^(2s)(x/2) underflows for large s; the normalisation cancels in the CDF
    log_d = 2.0 * s * np.log(np.maximum(np.cos(0.5 * grid), 1e-300))
    density = np.exp(log_d - log_d.max())
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(grid))])
    return np.interp(np.asarray(u, dtype=float), cdf / cdf[-1], grid)


def wave_components(sea: SeaState, seed: int, n: int = DEFAULT_COMPONENTS) -> WaveComponents:
    """Seeded components of an irregular record of ``sea`` (same seed, same record)."""
    if not (isinstance(n, int) and n >= 8):
        raise SeaStateError(f"{n!r} components is too few; valid: an integer >= 8", field="components")
    rng = np.random.default_rng(seed)
    lo, hi = OMEGA_RANGE[0] * sea.wp, OMEGA_RANGE[1] * sea.wp
    dw = (hi - lo) / n
    omega = lo + dw * (np.arange(n) + rng.uniform(0.0, 1.0, n))
    amplitude = np.sqrt(2.0 * jonswap(omega, sea) * dw)
    phase = rng.uniform(0.0, 2.0 * math.pi, n)
    direction = None  # drawn after the phases: a long-crested record is the same with or without spreading
    if sea.spreading is not None:
        direction = sea.heading + spreading_angles(sea.spreading, rng.uniform(0.0, 1.0, n))
    for arr in (omega, amplitude, phase) + (() if direction is None else (direction,)):
        arr.setflags(write=False)
    return WaveComponents(sea=sea, omega=omega, amplitude=amplitude, phase=phase, seed=int(seed), direction=direction)
