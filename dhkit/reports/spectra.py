"""Power spectral density of a sampled signal: Welch's method (numpy only), one-sided, in [unit^2/Hz]."""

from __future__ import annotations

import numpy as np


def welch_psd(x: np.ndarray, dt: float, segment: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(f [Hz], psd [x-unit^2/Hz])`` of ``x`` ``(N,)`` sampled every ``dt`` [s], by Welch's method.

    Segments of ``segment`` samples (default ``N // 4``, at least 256 or all of ``x``) overlap by half,
    each has its mean removed and a periodic Hann window; the one-sided density is scaled so that it
    integrates over ``f`` to the variance of ``x`` (Parseval), as ``scipy.signal.welch`` does.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2 or not dt > 0:
        raise ValueError("a spectrum needs at least 2 samples and dt > 0")
    length = min(n, max(256, n // 4)) if segment is None else min(int(segment), n)
    step = max(1, length // 2)
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(length) / length)  # periodic Hann
    scale = dt / float(window @ window)  # density: 1 / (fs * sum(w^2))
    starts = range(0, n - length + 1, step)
    power = np.zeros(length // 2 + 1)
    for s in starts:
        seg = x[s:s + length]
        power += np.abs(np.fft.rfft((seg - seg.mean()) * window)) ** 2
    power *= scale / len(starts)
    power[1:-1 if length % 2 == 0 else None] *= 2.0  # one-sided: fold the negative frequencies in
    return np.fft.rfftfreq(length, dt), power
