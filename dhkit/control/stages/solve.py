"""The arm's stages: the solver, the branch / velocity guard, and the speed scaling of position mode.

The solver's answer is never commanded as it comes: it is clamped to the position limits (and, in velocity
mode, its joint velocity scaled into the speed limits), the guard decides what to move towards, and in
position mode the step towards it is scaled as a whole into the joints' speed limits (the tool keeps its
direction: a later stage only shortens a step along its straight line).
"""

from __future__ import annotations

import time

import numpy as np

from dhkit.control.branch import BranchGuard, GuardLimits
from dhkit.control.stages import Setup, SetupStage
from dhkit.control.tick import Tick
from dhkit.control.velocity_guard import VelocityGuard, stream_limit
from dhkit.model.dh import matrix_rpy, rpy_matrix

DEFAULT_BUDGET_FRACTION = 0.5  # of the tick: the solver's time per step, the rest is for I/O
HORIZON_STEPS = 5.0  # velocity mode looks ahead until the step is 5 tolerances long (see horizon)
MAX_HORIZON = 0.5  # [s]


def scale_to_limits(qdot: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``qdot`` scaled down uniformly until every joint is within its limit (keeps the tool's direction)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(limit > 0, np.abs(qdot) / limit, np.where(qdot != 0, np.inf, 0.0))
    worst = float(ratio.max()) if ratio.size else 0.0
    out = qdot / worst if worst > 1.0 else qdot
    return np.clip(out, -limit, limit)  # the uniform scaling is exact; the clip only absorbs rounding


def horizon(xdot: np.ndarray, dt: float, tolerance: float) -> float:
    """How far ahead [s] the velocity solve looks.

    The solvers stop as soon as the target is within their tolerance, so a slow stick whose step
    ``|xdot| dt`` is below the tolerance would never move the robot. Solving for a point a few
    tolerances ahead along ``xdot`` and dividing by that horizon gives the same direction and speed.
    """
    speed = float(np.linalg.norm(xdot))
    if speed == 0.0:
        return dt
    return float(np.clip(HORIZON_STEPS * tolerance / speed, dt, max(dt, MAX_HORIZON)))


def orientation_weight(setup: Setup) -> float:
    """[m/rad] what 1 rad of orientation error counts: the solver's, else (its rule) 10 % of the reach."""
    weight = float(getattr(setup.solver, "orientation_weight", 0.0))
    return weight if weight > 0 else 0.1 * setup.robot.workspace.reach


def held_arm(tick: Tick, robot, reason: str) -> Tick:
    """The arm told to stay: position mode (and a hold) where it was last commanded, velocity mode where it
    is (``theta_a``, or as near as one tick from the last command gets); velocity zero."""
    if tick.mode == "velocity" and tick.source == "input":
        q = stream_limit(tick.theta_a, tick.theta_a, tick.q_last, robot.velocity_limit * tick.dt)[0]
    else:
        q = tick.q_last.copy()
    return tick.replace(q=q, qdot=np.zeros(robot.n), hold=True, reason=reason)


class SolveStage(SetupStage):
    """The solver's ``position`` (eq. 3) or ``velocity`` (eq. 4) for the tick's target, within the time
    budget (``time_budget``, default half the tick, never more than the solver's ``time_limit``).

    Where nothing is solved, the arm holds here: a hold (at the last command), the chain on the end
    effector, a released stick in velocity mode. No state of its own (the solver's warm start is the
    solver's: :meth:`Controller.reset <dhkit.control.controller.Controller.reset>` resets it)."""

    name = "solve"

    def budget(self, dt: float) -> float:
        budget = self.setup.time_budget if self.setup.time_budget is not None else DEFAULT_BUDGET_FRACTION * dt
        return min(budget, self.setup.solver.time_limit)

    def run(self, tick: Tick) -> Tick:
        robot = self.setup.robot
        if tick.source == "hold":
            return held_arm(tick, robot, tick.reason)
        if tick.chain != "arm":
            return held_arm(tick, robot, "chain is end_effector")
        if tick.mode == "position":
            return self._position(tick)
        return self._velocity(tick)

    def _position(self, tick: Tick) -> Tick:
        solver, robot = self.setup.solver, self.setup.robot
        start = time.perf_counter()
        res = solver.position(tick.target, q_seed=tick.q_last, rpy=tick.rpy, time_limit=self.budget(tick.dt))
        solve_time = time.perf_counter() - start
        answer = robot.clamp(np.where(np.isfinite(res.q), res.q, tick.q_last))
        return tick.replace(answer=answer, cut=res.reason.startswith("time_limit"), solved=True, error=res.error,
                            success=res.success, solve_time_s=solve_time, iterations=res.iterations)

    def _velocity(self, tick: Tick) -> Tick:
        solver, robot = self.setup.solver, self.setup.robot
        xdot, theta_a, dt = tick.xdot, tick.theta_a, tick.dt
        if not (np.any(xdot) or np.any(tick.rate)):  # a released stick stops the robot exactly where it is
            return held_arm(tick, robot, "stick released")
        h = horizon(xdot, dt, float(getattr(solver, "tolerance", 1e-3)))
        placement = robot.fk_batch_transforms(theta_a[None])[0]  # the tool at theta_a: one FK for both uses
        rpy = None
        if tick.orientation:
            rpy = matrix_rpy(placement[:3, :3]) + tick.rate * h
        start = time.perf_counter()
        res = solver.velocity(theta_a, xdot, h, rpy=rpy, time_limit=self.budget(dt))
        solve_time = time.perf_counter() - start
        qdot = np.where(np.isfinite(res.qdot), res.qdot, 0.0) if res.qdot is not None else np.zeros(robot.n)
        qdot = scale_to_limits(qdot, robot.velocity_limit)
        return tick.replace(answer=robot.clamp(theta_a + qdot * dt), horizon=h, rpy=rpy, solved=True,
                            target=placement[:3, 3] + xdot * dt, error=res.error,
                            success=res.success, solve_time_s=solve_time, iterations=res.iterations)


class GuardStage(SetupStage):
    """What the arm moves towards: in position mode the :class:`~dhkit.control.branch.BranchGuard` (the
    answer, the best answer near the last command, or a deliberate, slower change of branch), in velocity
    mode the :class:`~dhkit.control.velocity_guard.VelocityGuard` (the tool moves as commanded or less,
    else a damped step, a slide along the boundary or a hold). Nothing solved (a hold): nothing to guard;
    a hold, or a tick that is not position mode on the arm, resets the branch guard (a change of branch
    never resumes after the arm was held or driven otherwise). State: the two guards'."""

    name = "guard"

    def __init__(self, setup: Setup):
        super().__init__(setup)
        robot = setup.robot
        self.branch = BranchGuard(robot, GuardLimits.for_robot(robot, float(getattr(setup.solver, "tolerance", 1e-3))))
        self.velocity = VelocityGuard(robot)

    def reset(self) -> None:
        self.branch.reset()
        self.velocity.reset()

    def run(self, tick: Tick) -> Tick:
        if tick.source == "hold" or tick.mode != "position" or tick.chain != "arm":
            self.branch.reset()
        if tick.answer is None:
            return tick
        robot = self.setup.robot
        rotation = rpy_matrix(*tick.rpy) if tick.rpy is not None else None
        weight = orientation_weight(self.setup) if tick.rpy is not None else 0.0
        if tick.mode == "position":
            verdict = self.branch.check(tick.q_last, tick.target, tick.answer, cut=tick.cut, dt=tick.dt,
                                        max_step=robot.velocity_limit * tick.dt, rotation=rotation, weight=weight)
            changes = dict(wanted=robot.clamp(verdict.q), speed_limit=robot.velocity_limit * verdict.speed,
                           guard=verdict.source)
            if verdict.source != "solver":
                changes["reason"] = verdict.reason
        else:
            verdict = self.velocity.check(tick.theta_a, tick.answer, tick.xdot, tick.dt, q_prev=tick.q_last,
                                          rotation=rotation, weight=weight, turn=tick.dt / tick.horizon)
            q = verdict.q
            changes = dict(q=q, qdot=(q - tick.theta_a) / tick.dt, guard=verdict.source)
            if verdict.reason:
                changes["reason"] = verdict.reason
        if verdict.event is not None:
            changes.update(event=verdict.event.event, event_message=verdict.event.message)
        return tick.replace(**changes)


class SpeedStage(SetupStage):
    """Position mode: the step from the last command towards the guard's choice, scaled as a whole (not
    clipped per joint, so the tool keeps its direction) into the speed the guard allows (the joints' limits,
    slower for a change of branch), then clamped to the position limits. Velocity mode's step was scaled
    before its guard (the solve stage) and a hold has no step: nothing to do. No state."""

    name = "speed"

    def run(self, tick: Tick) -> Tick:
        if tick.wanted is None:
            return tick
        robot = self.setup.robot
        step = scale_to_limits((tick.wanted - tick.q_last) / tick.dt, tick.speed_limit) * tick.dt
        q = robot.clamp(tick.q_last + step)
        return tick.replace(q=q, qdot=(q - tick.q_last) / tick.dt)


__all__ = ["DEFAULT_BUDGET_FRACTION", "GuardStage", "SolveStage", "SpeedStage", "horizon", "orientation_weight",
           "scale_to_limits"]
