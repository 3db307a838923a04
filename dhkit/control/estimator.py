"""The vessel's motion estimated from an MRU stream: a Kalman filter on a wave-motion model tuned online.

Each of the six channels (the sensor point's surge, sway, heave [m], roll, pitch, yaw [rad]) is modelled
as a slow level with a trend (an integrated random walk: heading, static heel and trim, slow drift)
plus ``K`` wave components, each a damped oscillator driven through a second one (a 4th-order shaping
filter, so the model's spectrum falls as ``w^-8`` above the waves as a sea's does, not as ``w^-4``)::

    y = L + sum_k x_k + v,   L' = T,  T' = w_T,
    x_k'' + 2 z_k w_k x_k' + w_k^2 x_k = w_k^2 u_k,   u_k'' + 2 (0.7) w_k u_k' + w_k^2 u_k = w_k(t)

``v`` is the sensor's white noise, its variance measured online from the second differences of the
samples (``var(y_i - 2 y_(i-1) + y_(i-2)) = 6 sigma^2`` for white noise; the waves add ``(w^2 h^2)^2``
of their variance, nothing at 100 Hz). The components are tuned online to the dominant frequencies:
every ``retune_every`` [s] the spectrum of the last ``window`` [s] (less its noise floor) is cut into
``K`` log-spaced bands between its 3 % and 97 % energy quantiles; component ``k`` sits at its band's
centre, with the band's width as its damping (``2 z w`` is the half-power width) and the band's
variance as its own (the forcing's intensity from the stationary Lyapunov solution). So the filter
passes the wave band with no lag (the model's own dynamics) and rejects the noise outside it. A
measurement is valid at its time stamp; :meth:`predict` propagates the state to any later time with
the model's exact transition (``expm`` by eigen-decomposition), which extrapolates a known latency.
"""

from __future__ import annotations

import math

import numpy as np

CHANNELS = 6
ANGLE = np.array([False, False, False, True, True, True])
R_FLOOR = np.array([2e-4] * 3 + [2e-6] * 3) ** 2  # [m^2, rad^2] a perfect sensor is trusted this much
P_PRIOR = np.array([1.0] * 3 + [math.radians(2.0)] * 3) ** 2  # variance guessed before any data
BAND = (0.2, 3.0)  # [rad/s] where a vessel's wave motion lives (periods 2-30 s)
FLOOR_BAND = (4.0, 11.0)  # [rad/s] above it: the spectrum there is the sensor's noise
SLOW = 2 * math.pi / 100.0  # [rad/s] below this the level and trend take over from the oscillators
GRID_RATE = 4.0  # [Hz] the history is resampled to this for the spectrum
SHAPING_DAMPING = 0.7  # the shaping stage's damping (a Butterworth pair: no peak of its own)
ENERGY_TAILS = 0.03  # the components cover the spectrum between its 3 % and 97 % energy quantiles


def _wrap(a):
    return np.remainder(a + math.pi, 2 * math.pi) - math.pi


class WaveEstimator:
    """Pose and velocity ``(6,)`` of an MRU's sensor point at any time, from its samples (:meth:`update`)."""

    def __init__(self, oscillators: int = 3, *, window: float = 150.0, retune_every: float = 10.0,
                 warmup: float = 2.0, min_samples: int = 10):
        if not (isinstance(oscillators, int) and 1 <= oscillators <= 8):
            raise ValueError(f"oscillators must be an integer 1 to 8, got {oscillators!r}")
        self.k = oscillators
        self.window, self.retune_every = float(window), float(retune_every)
        self.warmup, self.min_samples = float(warmup), int(min_samples)
        n = 2 + 4 * oscillators
        self._h = np.zeros(n)
        self._h[0], self._h[2::4] = 1.0, 1.0  # y = L + sum x_k
        self._hv = np.zeros(n)
        self._hv[1], self._hv[3::4] = 1.0, 1.0  # y' = T + sum x_k'
        self.reset()

    def reset(self) -> None:
        self._x: np.ndarray | None = None  # (C, n)
        self._p: np.ndarray | None = None  # (C, n, n)
        self._t: float | None = None  # the last measurement's time [s]
        self._y: np.ndarray | None = None  # its value, unwrapped (C,)
        self._prev: list = []  # the last two (t, y) for the noise estimate
        self._d2 = np.zeros(CHANNELS)  # running mean of squared second differences
        self._d2_n = 0
        self._hist_t: list[float] = []
        self._hist_y: list[np.ndarray] = []
        self._first: float | None = None
        self._next_tune = 0.0
        self._phi_cache: tuple | None = None
        self.count = 0
        self.tuned = False  # the oscillators sit at measured frequencies
        self._defaults()

    def _defaults(self) -> None:
        self.omega = np.tile(np.geomspace(0.4, 1.2, self.k), (CHANNELS, 1))  # [rad/s] (C, K)
        self.zeta = np.full((CHANNELS, self.k), 0.25)
        self.variance = np.tile(P_PRIOR[:, None] / self.k, (1, self.k))  # (C, K)
        self._set_noise()

    def _set_noise(self) -> None:
        w, z = self.omega, self.zeta
        a = np.zeros((CHANNELS, self.k, 4, 4))  # each component's [x, x', u, u'] dynamics
        a[..., 0, 1] = a[..., 2, 3] = 1.0
        a[..., 1, 0], a[..., 1, 1], a[..., 1, 2] = -(w**2), -2 * z * w, w**2
        a[..., 3, 2], a[..., 3, 3] = -(w**2), -2 * SHAPING_DAMPING * w
        lam, vec = np.linalg.eig(a)
        self._eig = (lam, vec, np.linalg.inv(vec))
        # stationary covariance for a unit forcing: A S + S A' + e4 e4' = 0 (Kronecker form)
        eye = np.eye(4)
        kron = np.einsum("ij,ckab->ckiajb", eye, a).reshape(CHANNELS, self.k, 16, 16) + \
            np.einsum("ckij,ab->ckiajb", a, eye).reshape(CHANNELS, self.k, 16, 16)
        rhs = np.zeros((CHANNELS, self.k, 16))
        rhs[..., 15] = -1.0
        unit = np.linalg.solve(kron, rhs[..., None])[..., 0].reshape(CHANNELS, self.k, 4, 4)
        self._q = self.variance / unit[..., 0, 0]  # (C, K) forcing intensities giving each its variance
        self._stationary = unit * self._q[..., None, None]
        self._q_trend = (self._q / w**8).sum(axis=1) * w.mean(axis=1) ** 4 * SLOW**4
        self._phi_cache = None

    @property
    def noise(self) -> np.ndarray:
        """The sensor's white noise per sample as measured ``(6,)`` [m, rad] (std)."""
        return np.sqrt(self._r())

    @property
    def ready(self) -> bool:
        """Enough samples for a prediction (``warmup`` seconds and ``min_samples``)."""
        return (self._t is not None and self.count >= self.min_samples
                and self._t - self._first >= self.warmup)

    def _r(self) -> np.ndarray:
        if self._d2_n < 3:
            return np.maximum(R_FLOOR, P_PRIOR * 1e-4)
        return np.maximum(self._d2 / 6.0, R_FLOOR)

    # ---- the model -------------------------------------------------------------------------------
    def _phi(self, h: float) -> np.ndarray:
        """The exact transition ``(C, n, n)`` over ``h`` [s] (any sign)."""
        cache = self._phi_cache
        if cache is not None and cache[0] == h:
            return cache[1]
        n = 2 + 4 * self.k
        phi = np.zeros((CHANNELS, n, n))
        phi[:, 0, 0] = phi[:, 1, 1] = 1.0
        phi[:, 0, 1] = h
        lam, vec, inv = self._eig
        blocks = np.einsum("ckij,ckj,ckjl->ckil", vec, np.exp(lam * h), inv).real
        for k in range(self.k):
            j = 2 + 4 * k
            phi[:, j:j + 4, j:j + 4] = blocks[:, k]
        self._phi_cache = (h, phi)
        return phi

    def _process(self, h: float) -> np.ndarray:
        """Process noise ``(C, n, n)`` over ``h`` [s]: white acceleration on the trend and each shaping stage."""
        n = 2 + 4 * self.k
        q = np.zeros((CHANNELS, n, n))
        q[:, 0:2, 0:2] = self._q_trend[:, None, None] * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]])
        for k in range(self.k):
            j = 5 + 4 * k
            q[:, j, j] = self._q[:, k] * h
        return q

    # ---- the stream ------------------------------------------------------------------------------
    def update(self, t: float, y) -> None:
        """A sample ``y`` ``(6,)`` (surge, sway, heave [m], roll, pitch, yaw [rad]) valid at ``t`` [s];
        samples not after the last one are ignored."""
        t = float(t)
        y = np.asarray(y, dtype=float)
        if self._t is not None and t <= self._t:
            return
        if self._y is not None:  # angles unwrapped onto the last sample's turn
            y = np.where(ANGLE, self._y + _wrap(y - self._y), y)
        self._noise_sample(t, y)
        if self._x is None:
            self._start(t, y)
        else:
            h = t - self._t
            phi = self._phi(h)
            x = np.einsum("cij,cj->ci", phi, self._x)
            p = phi @ self._p @ phi.transpose(0, 2, 1) + self._process(h)
            ph = p @ self._h  # (C, n)
            s = ph @ self._h + self._r()
            gain = ph / s[:, None]
            x = x + gain * (y - x @ self._h)[:, None]
            p = p - gain[:, :, None] * ph[:, None, :]
            self._x, self._p = x, 0.5 * (p + p.transpose(0, 2, 1))
        self._t, self._y = t, y
        self.count += 1
        self._hist_t.append(t)
        self._hist_y.append(y)
        if t >= self._next_tune:
            self._tune()
            self._next_tune = t + self.retune_every

    def _start(self, t: float, y: np.ndarray) -> None:
        n = 2 + 4 * self.k
        self._first = t
        self._x = np.zeros((CHANNELS, n))
        self._x[:, 0] = y
        p = np.zeros((CHANNELS, n, n))
        total = self.variance.sum(axis=1)
        p[:, 0, 0] = total  # the first sample: level or wave, the next ones tell
        p[:, 1, 1] = total * SLOW**2
        for k in range(self.k):
            j = 2 + 4 * k
            p[:, j:j + 4, j:j + 4] = self._stationary[:, k]
        self._p = p

    def _noise_sample(self, t: float, y: np.ndarray) -> None:
        prev = self._prev
        if len(prev) == 2:
            (t0, y0), (t1, y1) = prev
            h0, h1 = t1 - t0, t - t1
            if abs(h1 - h0) <= 0.1 * max(h0, h1):  # evenly spaced: the second difference is the noise's
                d2 = (y - 2 * y1 + y0) ** 2
                self._d2_n += 1
                a = max(1.0 / self._d2_n, 1.0 / 2000.0)
                self._d2 = d2 if self._d2_n == 1 else (1 - a) * self._d2 + a * d2
        self._prev = (prev + [(t, y)])[-2:]

    def _tune(self) -> None:
        """The oscillators onto the spectrum of the last ``window`` seconds (see the module docstring)."""
        t = np.asarray(self._hist_t)
        keep = t >= t[-1] - self.window
        if not keep.all():
            first = int(np.argmax(keep))
            self._hist_t, self._hist_y = self._hist_t[first:], self._hist_y[first:]
            t = t[first:]
        span = t[-1] - t[0]
        if span < 5.0 or t.size < 20:
            return
        y = np.asarray(self._hist_y)
        grid = np.arange(t[0], t[-1], 1.0 / GRID_RATE)
        g = np.stack([np.interp(grid, t, y[:, c]) for c in range(CHANNELS)], -1)
        g = _detrend(g)
        if span < 30.0:  # too short to resolve a wave period: only the variance is measured
            var = np.maximum(g.var(axis=0) - self._r(), R_FLOOR * 10)
            self.variance = self.variance / self.variance.sum(axis=1, keepdims=True) * var[:, None]
            self._set_noise()
            return
        win = np.hanning(grid.size)
        spec = np.abs(np.fft.rfft(g * win[:, None], axis=0)) ** 2 * 2.0 / (GRID_RATE * (win**2).sum())
        w = 2 * math.pi * np.fft.rfftfreq(grid.size, 1.0 / GRID_RATE)
        dw = w[1] - w[0]
        floor_at = (w >= FLOOR_BAND[0]) & (w <= FLOOR_BAND[1])
        band = (w >= BAND[0]) & (w <= BAND[1])
        for c in range(CHANNELS):
            floor = float(np.median(spec[floor_at, c])) if floor_at.any() else 0.0
            s = np.clip(spec[band, c] - floor, 0.0, None) / (2 * math.pi)  # [unit^2 s/rad]
            wb = w[band]
            energy = np.cumsum(s) * dw
            total = energy[-1] if energy.size else 0.0
            if total <= 10 * R_FLOOR[c]:
                continue  # nothing in the wave band (a calm channel): keep what it has
            lo, hi = np.interp([ENERGY_TAILS, 1 - ENERGY_TAILS], energy / total, wb)
            edges = np.geomspace(lo, max(hi, 1.05 * lo), self.k + 1)  # log-spaced over where the energy is
            edges[0], edges[-1] = min(edges[0], wb[0]), max(edges[-1], wb[-1])
            for k in range(self.k):
                part = (wb >= edges[k]) & (wb < edges[k + 1])
                wk = math.sqrt(max(edges[k], lo) * min(edges[k + 1], hi))
                width = min(edges[k + 1], hi) - max(edges[k], lo)
                self.omega[c, k] = wk
                self.zeta[c, k] = float(np.clip(width / (2 * wk), 0.03, 0.5))
                self.variance[c, k] = max(float(s[part].sum() * dw), float(R_FLOOR[c]))
        self.tuned = True
        self._set_noise()

    # ---- the answer ------------------------------------------------------------------------------
    def predict(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(pose, velocity)`` ``(6,)`` of the sensor point at ``t`` [s] (angles wrapped to (-pi, pi])."""
        if self._x is None:
            raise ValueError("no MRU sample yet")
        x = np.einsum("cij,cj->ci", self._phi_for_predict(float(t) - self._t), self._x)
        pose, vel = x @ self._h, x @ self._hv
        pose = np.where(ANGLE, _wrap(pose), pose)
        return pose, vel

    def _phi_for_predict(self, h: float) -> np.ndarray:
        cache = self._phi_cache  # keep the update's cached step
        phi = self._phi(h)
        self._phi_cache = cache
        return phi

    def error_model(self) -> dict:
        """The tuned model ``{omega, zeta, std, noise}`` per channel (for reports)."""
        return {"omega": self.omega.copy(), "zeta": self.zeta.copy(), "std": np.sqrt(self.variance),
                "noise": self.noise}


def _detrend(g: np.ndarray) -> np.ndarray:
    idx = np.arange(g.shape[0], dtype=float)
    a = np.vstack([idx, np.ones_like(idx)]).T
    coef, *_ = np.linalg.lstsq(a, g, rcond=None)
    return g - a @ coef
