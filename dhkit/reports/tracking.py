"""Trajectory tracking (the paper's Fig. 4b): a scripted input through the live control loop.

The same loop as a teleoperation, without sockets: each tick ``t_k = k / rate`` the scripted path
gives the input vector ``s(t_k)``; :class:`~dhkit.control.controller.Controller` maps it (``k_p``,
``x_w``, ``k_v``), solves and clamps to the joint position and velocity limits;
:class:`~dhkit.control.actuators.SimulatedActuators` follow the command for one tick. Recorded at
each tick, before the command acts: the *desired* tool position (where the input says the tool
should be, :meth:`~dhkit.devices.script.ScriptedPath.tool_path`) and the *actual* one (FK of the
simulated joints), so the loop's own one-tick delay is part of the measured lag.

Start: the robot starts on the path (position mode: at the best achievable configuration for the
path's first point; velocity mode: at the one for the workspace centre ``x_w``), as an operator
who holds the stick still before moving it; the transient from home would otherwise dominate.

Measures: tracking error ``|desired - actual|`` per tick, its RMSE and maximum; the same against
the *reachable path* (the reachable point closest to each desired point, from
:mod:`dhkit.reports.reference`), which is what a perfect solver would follow where the path leaves
the workspace; the *lag*, the shift ``tau`` in ``[0, LAG_WINDOW]`` that best aligns
``reachable(t - tau)`` with ``actual(t)`` in the least-squares sense (for these smooth paths the
peak of their cross-correlation), found on a grid of a quarter tick; and the RMSE left once that
lag is removed (the shape error).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.reports.tracking_measures import estimate_lag, step_violations
from dhkit.reports.tracking_paths import (
    default_period,
    default_radius,
    desired_path,
    reachable_path,
    start_configuration,
)

MAX_STEPS = 100_000  # duration x rate at most: 33 min at 50 Hz (memory and time stay small)


@dataclass(frozen=True)
class TrackingResult:
    """One tracking run. ``N`` ticks, ``n`` joints. Positions ``(N, 3)`` [m], joints ``(N, n)`` (SI).

    ``t`` ``(N,)`` [s]; ``desired``, ``actual`` the tool positions at ``t``; ``reachable_path`` the
    reachable point closest to ``desired`` (the reference, where the path leaves the workspace it
    runs along its boundary; exact at up to :data:`REFERENCE_POINTS` ticks, see :func:`reachable_path`);
    ``q``, ``qdot`` the
    simulated joints at ``t``; ``q_cmd``, ``qdot_cmd`` the controller's command at ``t``;
    ``solve_time_s`` ``(N,)``; ``hold`` ``(N,)`` ticks where the arm held (released stick, ...).
    """

    robot: str
    joint_names: tuple[str, ...]
    path: str
    mode: str
    rate: float  # [Hz]
    solver: str
    settings: dict[str, Any]
    seed: int
    mapping: dict[str, Any]
    t: np.ndarray
    desired: np.ndarray
    actual: np.ndarray
    reachable_path: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    q_cmd: np.ndarray
    qdot_cmd: np.ndarray
    solve_time_s: np.ndarray
    hold: np.ndarray
    limit_violations: int
    velocity_violations: int
    step_violations: int = 0  # velocity mode: commands moving the tool further than commanded or backwards
    stream_violations: int = 0  # commands more than v_max dt from the previous one
    guarded_steps: int = 0  # velocity mode: ticks whose solver answer the velocity guard did not take

    @property
    def error(self) -> np.ndarray:
        """``|desired - actual|`` ``(N,)`` [m]."""
        return np.linalg.norm(self.desired - self.actual, axis=1)

    @property
    def excess(self) -> np.ndarray:
        """``|reachable_path - actual|`` ``(N,)`` [m]: the error the robot could have avoided."""
        return np.linalg.norm(self.reachable_path - self.actual, axis=1)

    @property
    def reachable(self) -> np.ndarray:
        """``(N,)``: ticks whose desired point is reachable (within the reference's 0.1 mm)."""
        from dhkit.reports.reference import REACHABLE_TOLERANCE

        return np.linalg.norm(self.reachable_path - self.desired, axis=1) < REACHABLE_TOLERANCE

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.error**2)))

    @property
    def max_error(self) -> float:
        return float(self.error.max())

    @cached_property
    def lag_fit(self) -> tuple[float, float]:
        """``(lag [s], rmse after removing it [m])`` (:func:`estimate_lag`), computed once."""
        return estimate_lag(self.t, self.reachable_path, self.actual)

    @property
    def lag(self) -> float:
        """[s] the delay of ``actual`` behind the reachable part of the path (see the module docstring)."""
        return self.lag_fit[0]

    def settings_text(self) -> str:
        s = self.settings
        parts = [
            f"tol {s['tolerance'] * 1e3:g} mm",
            f"time limit {s['time_limit'] * 1e3:g} ms",
            f"budget {s['budget'] * 1e3:.3g} ms/tick",
        ]
        parts += [f"{k}={v}" for k, v in sorted(s.get("params", {}).items())]
        if s.get("lag") is not None:
            parts.append(f"actuator lag {s['lag'] * 1e3:g} ms")
        parts.append(f"seed {self.seed}")
        return f"{self.solver} ({', '.join(parts)})"

    def summary(self) -> dict[str, Any]:
        lag, rmse_aligned = self.lag_fit
        excess = self.excess
        st = self.solve_time_s[~self.hold] if np.any(~self.hold) else self.solve_time_s
        return {
            "robot": self.robot,
            "path": self.path,
            "mode": self.mode,
            "rate_hz": self.rate,
            "solver": self.solver,
            "settings": self.settings,
            "seed": self.seed,
            "mapping": self.mapping,
            "steps": int(self.t.size),
            "duration_s": float(self.t[-1] + 1.0 / self.rate),
            "rmse_m": self.rmse,
            "max_error_m": self.max_error,
            "reachable_fraction": float(self.reachable.mean()),
            "rmse_vs_reachable_m": float(np.sqrt(np.mean(excess**2))),
            "max_vs_reachable_m": float(excess.max()),
            "lag_s": lag,
            "rmse_lag_compensated_m": rmse_aligned,
            "rmse_axes_m": np.sqrt(np.mean((self.desired - self.actual) ** 2, axis=0)).tolist(),
            "solve_time_s": {
                "median": float(np.median(st)),
                "p95": float(np.percentile(st, 95)),
                "max": float(st.max()),
            },
            "hold_steps": int(self.hold.sum()),
            "limit_violations": self.limit_violations,
            "velocity_violations": self.velocity_violations,
            "step_violations": self.step_violations,
            "stream_violations": self.stream_violations,
            "guarded_steps": self.guarded_steps,
        }


@dataclass(frozen=True)
class TrackingPlan:
    """A tracking run's options, validated and resolved (defaults filled in) before any work."""

    script: Any
    mapping: Any
    solver: str
    params: dict[str, Any]
    mode: str
    rate: float  # [Hz]
    duration: float  # [s]
    steps: int
    radius: float | None  # input units; None for a CSV path
    radius_auto: bool  # the radius was chosen so that the whole path is reachable
    period: float | None  # [s]; None for a CSV path
    lag: float | None  # [s]


def _check_positive(name: str, value, unit: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InvalidParameterError(f"{name} must be a finite value > 0 {unit}, got {value}")


def plan_tracking(
    robot,
    path: str = "circle",
    *,
    mode: str = "position",
    solver: str = "memetic",
    rate: float = 50.0,
    duration: float | None = None,
    period: float | None = None,
    radius: float | None = None,
    lag: float | None = None,
    seed: int = 0,
    params: dict[str, Any] | None = None,
    mapping=None,
) -> TrackingPlan:
    """Check every option of :func:`run_tracking` and fill in the defaults; raises before any work.

    Bounds: ``rate`` and ``duration`` > 0 and ``duration * rate`` at most :data:`MAX_STEPS` ticks;
    ``radius`` in (0, 1] (default: :func:`default_radius`); ``period``, ``lag`` > 0; ``seed`` >= 0;
    the solver and its parameters as :func:`dhkit.solvers.make_solver` accepts them; a CSV path
    readable (UTF-8) and well formed.
    """
    from dhkit.control.mapping import MODES, Mapping
    from dhkit.devices.script import PATHS, make_path
    from dhkit.solvers.base import make_solver

    if mode not in MODES:
        raise InvalidParameterError(f"mode '{mode}' is not one of {', '.join(MODES)}")
    _check_positive("rate", rate, "Hz")
    _check_positive("duration", duration, "s")
    _check_positive("period", period, "s")
    _check_positive("lag", lag, "s")
    if radius is not None and not (math.isfinite(radius) and 0 < radius <= 1):
        raise InvalidParameterError(f"radius must be in (0, 1] input units, got {radius}")
    if seed < 0:
        raise InvalidParameterError(f"seed must be >= 0, got {seed}")
    if duration is not None and duration * rate > MAX_STEPS:
        raise InvalidParameterError(
            f"duration x rate = {duration:g} s x {rate:g} Hz = {duration * rate:.3g} ticks; "
            f"at most {MAX_STEPS} (e.g. {MAX_STEPS / rate:g} s at {rate:g} Hz)"
        )
    params = dict(params or {})
    params.pop("seed", None)
    make_solver(solver, robot, seed=seed, **params)  # unknown solver or bad parameter: fail now
    mapping = mapping if mapping is not None else Mapping.for_robot(robot)
    scripted = path in PATHS
    auto = scripted and radius is None
    if scripted:
        if radius is None:
            radius = default_radius(robot, path, mapping, mode, period)
        if period is None:
            period = default_period(mapping, radius, mode)
    try:
        script = make_path(
            path, mode=mode, radius=radius if radius is not None else 0.5, period=period if period is not None else 8.0
        )
    except UnicodeDecodeError as exc:
        data = Path(path).read_bytes()
        line = data[: exc.start].count(b"\n") + 1
        raise InvalidParameterError(f"{path}:{line}: not UTF-8 text (a CSV file with a header row t,x,y,z)") from None
    if duration is None:
        duration = float(getattr(script, "period", None) or script.duration)
        _check_positive("duration (the CSV's length)", duration, "s")
        if duration * rate > MAX_STEPS:
            raise InvalidParameterError(
                f"the path lasts {duration:g} s: {duration * rate:.3g} ticks at {rate:g} Hz; "
                f"at most {MAX_STEPS}: give --duration or a lower --rate"
            )
    steps = max(2, int(round(duration * rate)))
    return TrackingPlan(
        script=script,
        mapping=mapping,
        solver=solver,
        params=params,
        mode=mode,
        rate=float(rate),
        duration=float(duration),
        steps=steps,
        radius=radius if scripted else None,
        radius_auto=auto,
        period=period if scripted else None,
        lag=lag,
    )


def run_tracking(
    robot,
    path: str = "circle",
    *,
    mode: str = "position",
    solver: str = "memetic",
    rate: float = 50.0,
    duration: float | None = None,
    period: float | None = None,
    radius: float | None = None,
    lag: float | None = None,
    seed: int = 0,
    params: dict[str, Any] | None = None,
    mapping=None,
    time_budget: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    plan: TrackingPlan | None = None,
    anti_sway: str = "off",
    phase: Callable[[str], None] | None = None,
) -> TrackingResult:
    """Drive the control loop along ``path`` (``circle``, ``line``, ``figure8`` or a CSV file).

    ``anti_sway``: ``off`` or a shaper (``zv``, ``zvd``, ``ei``, see :mod:`dhkit.control.shaping`) applied to
    the command (the simulated joints have no hook, so ``feedback`` has nothing to measure and is refused).

    ``period`` [s] of a scripted path defaults to :func:`default_period`; ``duration`` [s] to one
    period (or the CSV file's length); ``radius`` to :func:`default_radius` (the largest whose path
    is wholly reachable). ``plan``: the result of :func:`plan_tracking` for these options (skips
    the checks a second time). ``progress(advance, total)`` is called after each tick, ``phase(name)``
    when a long phase after the loop starts (the closest reachable points, the lag), so a caller can
    show that work goes on; every phase after the loop is linear in the ticks or bounded.
    """
    from dhkit.control.actuators import SimulatedActuators
    from dhkit.control.controller import Controller
    from dhkit.control.stages.solve import DEFAULT_BUDGET_FRACTION
    from dhkit.solvers.base import make_solver

    if plan is None:
        plan = plan_tracking(
            robot,
            path,
            mode=mode,
            solver=solver,
            rate=rate,
            duration=duration,
            period=period,
            radius=radius,
            lag=lag,
            seed=seed,
            params=params,
            mapping=mapping,
        )
    script, mapping, params, steps, rate = plan.script, plan.mapping, plan.params, plan.steps, plan.rate
    mode, solver, lag = plan.mode, plan.solver, plan.lag
    dt = 1.0 / rate
    solver_obj = make_solver(solver, robot, seed=seed, **params)
    controller = Controller(robot, solver_obj, mapping, mode=mode, time_budget=time_budget)
    if anti_sway != "off":
        from dhkit.control.shaping import SHAPERS, AntiSway

        if anti_sway not in SHAPERS:
            raise InvalidParameterError(f"anti_sway '{anti_sway}' is not one of off, {', '.join(SHAPERS)} here "
                                        "(feedback needs a measured hook swing: the sway report runs it)")
        controller.set_anti_sway(AntiSway(anti_sway))
    t = np.arange(steps) * dt

    start_point = mapping.position(script(0.0).axis(0, 3)) if mode == "position" else mapping.x_w
    q0 = start_configuration(robot, start_point)
    actuators = SimulatedActuators(robot, lag=lag, q0=q0)
    controller.sync(q0, actuators.theta_sub)
    x_start = robot.fk_batch(q0[None])[0]
    desired = desired_path(script, mapping, t, x_start, mode, dt)

    n = robot.n
    q, qdot = np.empty((steps, n)), np.empty((steps, n))
    q_cmd, qdot_cmd = np.empty((steps, n)), np.empty((steps, n))
    solve_time, hold = np.zeros(steps), np.zeros(steps, dtype=bool)
    xdot, guarded = np.zeros((steps, 3)), np.zeros(steps, dtype=bool)
    theta_a, thetadot_a = actuators.theta, actuators.thetadot
    for k in range(steps):
        q[k], qdot[k] = theta_a, thetadot_a
        cmd = controller.step(script(t[k]), theta_a, dt, theta_sub_a=actuators.theta_sub)
        q_cmd[k], qdot_cmd[k] = cmd.q, cmd.qdot
        solve_time[k], hold[k] = cmd.solve_time_s, cmd.hold
        if cmd.xdot is not None:
            xdot[k] = cmd.xdot
        guarded[k] = cmd.mode == "velocity" and cmd.guard not in ("", "solver")
        theta_a, thetadot_a = actuators.step(cmd, dt)
        if progress:
            progress(1, steps)
    if phase:
        phase("closest reachable points")
    actual = robot.fk_batch(q)
    closest = reachable_path(robot, desired)
    tol = 1e-9
    outside = np.any((q_cmd < robot.lower - tol) | (q_cmd > robot.upper + tol), axis=1)
    too_fast = np.any(np.abs(qdot_cmd) > robot.velocity_limit * (1 + 1e-9) + tol, axis=1)
    bad_step, bad_stream = step_violations(robot, q, q_cmd, xdot * dt, dt, moving=(~hold) & (mode == "velocity"))
    # the controller's rule: the given budget or a share of the tick, never above the solver's limit
    budget = min(time_budget if time_budget is not None else DEFAULT_BUDGET_FRACTION * dt, solver_obj.time_limit)
    settings = {
        "name": solver_obj.name,
        "tolerance": solver_obj.tolerance,
        "time_limit": solver_obj.time_limit,
        "budget": budget,
        "lag": lag,
        "radius": plan.radius,
        "radius_auto": plan.radius_auto,
        "period": plan.period,
        "params": {k: v for k, v in params.items() if k not in ("tolerance", "time_limit")},
        "weights": [float(w) for w in getattr(solver_obj, "weights", (1.0, 1.0, 1.0))],  # w_x, w_y, w_z
    }
    if anti_sway != "off":
        settings["anti_sway"] = controller.anti_sway.describe()
    arrays = dict(
        t=t,
        desired=desired,
        actual=actual,
        reachable_path=closest,
        q=q,
        qdot=qdot,
        q_cmd=q_cmd,
        qdot_cmd=qdot_cmd,
        solve_time_s=solve_time,
        hold=hold,
    )
    for arr in arrays.values():
        arr.setflags(write=False)
    label = Path(path).name if path not in ("circle", "line", "figure8") else path
    result = TrackingResult(
        robot=robot.name,
        joint_names=tuple(robot.joint_names),
        path=label,
        mode=mode,
        rate=float(rate),
        solver=solver,
        settings=settings,
        seed=seed,
        mapping=mapping.to_json(),
        limit_violations=int((outside | bad_step | bad_stream).sum()),
        velocity_violations=int(too_fast.sum()),
        step_violations=int(bad_step.sum()),
        stream_violations=int(bad_stream.sum()),
        guarded_steps=int(guarded.sum()),
        **arrays,
    )
    if phase:
        phase("lag")
    result.lag_fit  # noqa: B018 - computed now, under its phase, and cached for the summary
    return result


__all__ = [
    "TrackingPlan",
    "TrackingResult",
    "plan_tracking",
    "run_tracking",
]
