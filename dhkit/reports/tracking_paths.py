"""The paths of a tracking run: the desired one, the closest reachable one, its default period and radius."""

from __future__ import annotations

import math

import numpy as np

REFERENCE_POINTS = 500  # ticks at which the closest reachable point is computed exactly
RADII = (0.5, 0.4, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05)  # default radius: the largest fully reachable
RADIUS_CHECK_POINTS = 96  # points of the path checked against the reference for the default radius


def default_period(mapping, radius: float, mode: str, shortest: float = 8.0) -> float:
    """A scripted path's period [s] that the joints can follow: at least ``shortest``.

    Position mode: the path's peak speed ``2 pi radius max(k_p) / period`` is held to the mapping's
    comfortable tool speed ``k_v`` (a 40 m crane circles in minutes, a youBot in seconds). Velocity
    mode already moves at ``k_v * radius`` whatever the period.
    """
    if mode != "position":
        return shortest
    speed = float(np.max(mapping.k_v))
    if speed <= 0:
        return shortest
    return float(max(shortest, math.ceil(2 * math.pi * radius * float(np.max(mapping.k_p)) / speed)))


def desired_path(script, mapping, t: np.ndarray, x_start: np.ndarray, mode: str, dt: float) -> np.ndarray:
    """Where the input says the tool should be at ``t`` ``(N,)``: ``(N, 3)`` [m]."""
    if hasattr(script, "tool_path"):
        return script.tool_path(t, mapping, x_start=x_start)
    axes = np.array([script(ti).axis(0, 3) for ti in t])
    if mode == "position":  # eq. (1) row by row: x_ds = k_p * s + x_w
        return mapping.k_p * axes + mapping.x_w
    # velocity: the integral of eq. (2), k_v * s, advanced one tick per sample like the loop
    steps = mapping.k_v * axes * dt
    return x_start + np.concatenate([np.zeros((1, 3)), np.cumsum(steps[:-1], axis=0)])


def reachable_path(robot, desired: np.ndarray, points: int = REFERENCE_POINTS) -> np.ndarray:
    """The reachable point closest to each of ``desired`` ``(N, 3)``: exact at ``points`` ticks.

    Between those ticks the *offset* from the desired point is interpolated, not the point itself:
    where the path is reachable the offset is zero and the result is the desired point exactly.
    """
    from dhkit.reports.reference import reference

    count = desired.shape[0]
    idx = np.unique(np.linspace(0, count - 1, min(points, count)).round().astype(int))
    exact = np.asarray(reference(robot, desired[idx]).position)
    if idx.size == count:
        return exact
    offset = exact - desired[idx]
    ticks = np.arange(count)
    return desired + np.stack([np.interp(ticks, idx, offset[:, k]) for k in range(3)], axis=1)


def start_configuration(robot, point: np.ndarray) -> np.ndarray:
    """The best achievable configuration for ``point`` (3,) [m]: where a tracking run starts."""
    from dhkit.reports.reference import reference

    return np.array(reference(robot, np.asarray(point, dtype=float)[None]).q[0])


def default_radius(robot, path: str, mapping, mode: str, period: float | None = None) -> float:
    """The largest of :data:`RADII` whose whole scripted path the robot can reach (the reference).

    Checked at :data:`RADIUS_CHECK_POINTS` points of one period; if none is fully reachable the
    smallest. A path the robot cannot follow would measure the workspace, not the solver.
    """
    from dhkit.devices.script import make_path
    from dhkit.reports.reference import reference

    for radius in RADII:
        per = period if period is not None else default_period(mapping, radius, mode)
        script = make_path(path, mode=mode, radius=radius, period=per)
        t = np.linspace(0.0, per, RADIUS_CHECK_POINTS, endpoint=False)
        pts = script.tool_path(t, mapping, x_start=mapping.x_w)
        if bool(np.all(reference(robot, pts).reachable)):
            return radius
    return RADII[-1]
