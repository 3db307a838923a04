"""What a tracking run measures beyond its error: the lag (the shift aligning desired and actual), step violations."""

from __future__ import annotations

import math

import numpy as np

LAG_WINDOW = 2.0  # [s] longest lag searched (also at most half the run)
LAG_CANDIDATES = 400  # shifts tried per search level (2 s at a quarter tick of 50 Hz: one level)
LAG_REFINE = 20  # each further level tries this many shifts across two steps of the level before
LAG_POINTS = 4000  # ticks the alignment is measured on (evenly spread); all of them in shorter runs


def estimate_lag(
    t: np.ndarray, desired: np.ndarray, actual: np.ndarray, window: float = LAG_WINDOW
) -> tuple[float, float]:
    """``(lag [s], rmse [m] after shifting)``: the ``tau`` minimising ``|desired(t - tau) - actual(t)|``.

    ``tau`` on a grid of a quarter tick in ``[0, min(window, half the run)]``. The work is bounded
    whatever the rate and the length: at most :data:`LAG_CANDIDATES` shifts are tried on a coarser
    grid when a quarter tick would need more, then the best one is refined on finer grids
    (:data:`LAG_REFINE` shifts each) down to the quarter tick; each shift is measured on at most
    :data:`LAG_POINTS` ticks. At 50 Hz and a 2 s window this is the plain quarter-tick search.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 4:
        return 0.0, float(np.sqrt(np.mean(np.sum((desired - actual) ** 2, axis=1))))
    dt = float(np.median(np.diff(t)))
    top = min(window, 0.5 * (t[-1] - t[0]))
    fine = dt / 4
    sample = np.unique(np.linspace(0, t.size - 1, min(t.size, LAG_POINTS)).round().astype(int))
    ts, act = t[sample], actual[sample]

    def misfit(tau: float) -> float:
        keep = ts - tau >= t[0]  # compare only where the shifted desired signal exists
        shifted = np.stack([np.interp(ts[keep] - tau, t, desired[:, k]) for k in range(3)], axis=1)
        return float(np.sqrt(np.mean(np.sum((shifted - act[keep]) ** 2, axis=1))))

    def search(taus) -> tuple[float, float]:
        best_tau, best = 0.0, math.inf
        for tau in taus:
            value = misfit(float(tau))
            if value < best - 1e-15:
                best_tau, best = float(tau), value
        return best_tau, best

    step = max(fine, top / LAG_CANDIDATES)
    best_tau, best = search(np.arange(0.0, top + 1e-12, step))
    while step > fine * (1 + 1e-9):  # a coarser grid than a quarter tick: refine around its best
        step_next = max(fine, 2 * step / LAG_REFINE)
        low, high = max(0.0, best_tau - step), min(top, best_tau + step)
        taus = np.arange(round(low / fine) * fine, high + 1e-12, step_next)
        tau, value = search(taus)
        if value < best - 1e-15:
            best_tau, best = tau, value
        step = step_next
    return best_tau, best


def step_violations(robot, theta_a, q_cmd, commanded, dt: float, moving) -> tuple[np.ndarray, np.ndarray]:
    """``(tool, stream)`` ``(N,)`` booleans per tick: the command's tool step ``FK(q_cmd) - FK(theta_a)``
    longer than ``commanded`` ``(N, 3)`` [m] + 1 mm or more than 90 deg off it (only where ``moving``), and
    a command more than ``v_max dt`` from the previous one (the velocity guard's rules, measured)."""
    from dhkit.control.velocity_guard import BACKWARD, STEP_SLACK

    step = robot.fk_batch(q_cmd) - robot.fk_batch(theta_a)
    wanted = np.linalg.norm(commanded, axis=1)
    backward = -np.einsum("ij,ij->i", step, commanded) / np.maximum(wanted, 1e-300)
    longer = np.linalg.norm(step, axis=1) > wanted + STEP_SLACK + 1e-9
    tool = moving & (longer | ((wanted > 0) & (backward > BACKWARD)))
    stream = np.zeros(len(q_cmd), dtype=bool)
    stream[1:] = np.any(np.abs(np.diff(q_cmd, axis=0)) > robot.velocity_limit * dt * (1 + 1e-9) + 1e-12, axis=1)
    return tool, stream
