"""One control step of the paper's loop (its Fig. 1), with no sockets: input vector -> joint command.

``Controller.step(s, theta_a, dt)``: the input ``s`` (see :mod:`dhkit.control.mapping`) is scaled by
the :class:`Mapping` (eq. 1 or 2), handed to the solver's ``position`` (eq. 3) or ``velocity``
(eq. 4), and the result is clamped to the joint position AND velocity limits whatever the solver
returned. In position mode the :class:`~dhkit.control.branch.BranchGuard` stands between the two: it
keeps the arm on its branch (an answer on another branch, or a cut solve worse than the best answer
near the last command, is not commanded; a change of branch is a deliberate, slower move announced
by ``Command.event``). In velocity mode the :class:`~dhkit.control.velocity_guard.VelocityGuard` does: a
command moves the tool at most the commanded step + 1 mm, never more than 90 deg off it (else a damped
step, a slide along the boundary or a hold). The server, the reports and the tests all use this same step.

Guarantees of every :class:`Command` (the property the tests check over every solver):

- ``lower <= q <= upper`` and ``|qdot| <= velocity_limit`` (the same for the sub-chain);
- ``|q - q_ref| <= velocity_limit * dt``, where ``q_ref`` is the previous command (both modes) and, in
  velocity mode, also ``theta_a``, so a command is always reachable within one tick.
- with ``<keepout>`` zones in the robot file: no command inside a zone, no step through one from a clear
  start (the last stage, :mod:`dhkit.control.keepout`, cuts it and names the zone in ``Command.keepout``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dhkit.control.branch import BranchGuard, GuardLimits
from dhkit.control.mapping import CHAINS, MODES, NEUTRAL, ControlInput, Mapping
from dhkit.control.velocity_guard import VelocityGuard, stream_limit
from dhkit.errors import InvalidConfigurationError, InvalidParameterError
from dhkit.model.dh import matrix_rpy, rpy_matrix

DEFAULT_BUDGET_FRACTION = 0.5  # of the tick: the solver's time per step, the rest is for I/O
HORIZON_STEPS = 5.0  # velocity mode looks ahead until the step is 5 tolerances long (see _horizon)
MAX_HORIZON = 0.5  # [s]


@dataclass(frozen=True)
class Command:
    """The joint command of one tick. Shapes: ``q``, ``qdot`` ``(n,)``; ``q_sub``, ``qdot_sub`` ``(m,)``.

    ``target`` ``(3,)`` is the tool position the solver was asked for (``x_ds`` in position mode,
    ``x_a + xdot_ds * h`` in velocity mode), ``None`` when the arm holds; ``position`` ``(3,)`` is
    FK(``q``). ``hold`` is true when the arm was told to stay where it is (dead man, chain switched to
    the end effector, released stick in velocity mode); ``reason`` says why (and, in position mode,
    why the solver's answer was not taken). ``guard`` says what position mode moved towards
    (``solver``, ``local``: the best answer near the last command, ``branch_change``) or what velocity
    mode commanded (``solver``, ``damped``, ``slide``, ``hold``); ``event`` (``branch_change``,
    ``branch_changed``, ``velocity_guard``, ``velocity_guard_clear``) and ``event_message`` are for a
    status message.
    """

    seq: int
    t: float  # [s] controller time: the sum of the dt of every step
    dt: float  # [s]
    mode: str
    chain: str
    q: np.ndarray
    qdot: np.ndarray
    position: np.ndarray
    target: np.ndarray | None = None
    xdot: np.ndarray | None = None  # (3,) [m/s] xdot_ds in velocity mode
    rpy: np.ndarray | None = None  # (3,) [rad] orientation target when orientation is on
    q_sub: np.ndarray | None = None
    qdot_sub: np.ndarray | None = None
    error: float | None = None  # [m] |target - FK(solver's q)|
    success: bool | None = None
    solver: str | None = None
    solve_time_s: float = 0.0
    iterations: int = 0
    hold: bool = False
    reason: str = ""
    guard: str = ""  # solver, local, branch_change (branch.py); solver, damped, slide, hold (velocity_guard.py)
    event: str | None = None  # branch_change(d), velocity_guard(_clear): to be announced as a status event
    event_message: str = ""
    keepout: str | None = None  # the keep-out zone this command was stopped at (None: not stopped)


def _readonly(arr: np.ndarray | None) -> np.ndarray | None:
    if arr is None:
        return None
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


class Controller:
    """The control logic the server runs each tick; holds mode, chain, button edges and the last command.

    ``solver`` is a :class:`~dhkit.solvers.base.Solver` or a registered name. ``time_budget`` [s]
    bounds the solver's time per step (default half the tick, never more than the solver's own
    ``time_limit``); a GA continues from its carried population on the next step. ``orientation``
    (default: robots with 6 or more joints) turns on the roll-pitch-yaw axes ``axes[3:6]``.
    ``sub_axes`` are the axes that drive the sub-chain's joints while the chain is ``end_effector``
    (default z first: ``axes[2]`` drives the winch).
    """

    def __init__(
        self,
        robot,
        solver="dls",
        mapping: Mapping | None = None,
        *,
        mode: str = "position",
        chain: str = "arm",
        time_budget: float | None = None,
        orientation: bool | None = None,
        mode_button: int = 0,
        chain_button: int = 1,
        sub_axes: tuple[int, ...] | None = None,
    ):
        if isinstance(solver, str):
            from dhkit.solvers.base import make_solver

            solver = make_solver(solver, robot)
        if mode not in MODES:
            raise InvalidParameterError(f"mode '{mode}' is not one of {', '.join(MODES)}")
        if chain not in CHAINS:
            raise InvalidParameterError(f"chain '{chain}' is not one of {', '.join(CHAINS)}")
        if time_budget is not None and not time_budget > 0:
            raise InvalidParameterError(f"time_budget must be > 0 s, got {time_budget}")
        self.robot = robot
        self.solver = solver
        self.mapping = mapping if mapping is not None else Mapping.for_robot(robot)
        self._check_mapping(self.mapping)
        self.mode = mode
        self.sub = robot.end_effector
        self.chain = chain if self.sub is not None else "arm"
        self.time_budget = time_budget
        self.orientation = robot.n >= 6 if orientation is None else bool(orientation)
        self.mode_button, self.chain_button = int(mode_button), int(chain_button)
        m = self.sub.n if self.sub is not None else 0
        self.sub_axes = tuple(sub_axes) if sub_axes is not None else tuple((2, 1, 0, 3, 4, 5)[:m])
        if len(self.sub_axes) != m:
            raise InvalidParameterError(
                f"sub_axes has {len(self.sub_axes)} entries; the sub-chain has {m} joints"
            )
        self.branch_guard = BranchGuard(robot, GuardLimits.for_robot(robot, float(getattr(solver, "tolerance", 1e-3))))
        self.velocity_guard = VelocityGuard(robot)
        self.reset()

    # ---- state ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the last command, the button state and the solver's warm start."""
        self._q: np.ndarray | None = None
        self._q_sub: np.ndarray | None = None
        self._buttons: tuple[bool, ...] = ()
        self._seq = 0
        self._t = 0.0
        self.solver.reset()
        self.branch_guard.reset()
        self.velocity_guard.reset()
        self._keep_out_zone = self._keep_out_pending = self._keep_out_sent = self._keep_out_qdot = None

    def warm_up(self) -> None:
        """Solve a few targets (easy, far, unreachable) so that lazily built solver caches (sample
        tables, a memetic archive) are built now rather than on the first ticks; then reset."""
        ws = self.robot.workspace
        for target in (self.mapping.x_w, ws.upper, ws.lower, ws.center):
            self.solver.position(target, q_seed=self.robot.home, time_limit=self.solver.time_limit)
        self.reset()

    def sync(self, theta_a, theta_sub_a=None) -> None:
        """Resume from the robot's actual state (a view (re)connected): the next command starts there."""
        self._q = self.robot.clamp(self.robot.check_q(theta_a))
        self.branch_guard.reset()
        self.velocity_guard.reset()
        self._keep_out_sent = self._keep_out_qdot = None
        if self.sub is not None:
            self._q_sub = self._sub_state(theta_sub_a)

    @property
    def last_q(self) -> np.ndarray | None:
        """The last commanded arm joints ``(n,)``, or ``None`` before the first step."""
        return None if self._q is None else self._q.copy()

    def set_mapping(self, mapping: Mapping) -> None:
        """Change the scaling at run time (takes effect on the next step)."""
        self._check_mapping(mapping)
        self.mapping = mapping

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise InvalidParameterError(f"mode '{mode}' is not one of {', '.join(MODES)}")
        self.mode = mode

    def set_chain(self, chain: str) -> None:
        if chain not in CHAINS:
            raise InvalidParameterError(f"chain '{chain}' is not one of {', '.join(CHAINS)}")
        if chain == "end_effector" and self.sub is None:
            raise InvalidParameterError(
                f"robot '{self.robot.name}' has no end-effector sub-chain; chain must be arm"
            )
        self.chain = chain

    def _check_mapping(self, mapping: Mapping) -> None:
        m = self.robot.end_effector.n if self.robot.end_effector is not None else 0
        if mapping.sub_center.size != m:
            raise InvalidParameterError(
                f"mapping has {mapping.sub_center.size} sub-chain entries; "
                f"robot '{self.robot.name}' has {m} sub-chain joints"
            )

    # ---- one step ---------------------------------------------------------------------------------
    def step(self, s, theta_a, dt: float, *, theta_sub_a=None) -> Command:
        """One tick: input ``s`` (:class:`ControlInput` or axes ``(k,)``), actual joints ``theta_a`` (n,)."""
        s = ControlInput.coerce(s)
        dt = self._check_dt(dt)
        theta_a = self._arm_state(theta_a)
        self._apply_switches(s)
        if self._q is None:
            self._q = theta_a.copy()
        q_sub_a = self._sub_state(theta_sub_a) if self.sub is not None else None
        q_sub_actual, q_sub_a = q_sub_a, self._operator_rope(q_sub_a)  # at sea: less the heave compensation
        self._anti_sway_rope(q_sub_actual)
        if self.sub is not None and self._q_sub is None:
            self._q_sub = q_sub_a.copy()
        keep_out_from = self._keep_out_reference(theta_a, q_sub_actual)

        if self.chain != "arm" or self.mode != "position":
            self.branch_guard.reset()  # a change of branch never resumes after the arm was driven otherwise
        if self.chain == "arm":
            arm = (
                self._position_step(s, dt) if self.mode == "position" else self._velocity_step(s, theta_a, dt)
            )
        else:
            arm = self._hold_arm(theta_a, dt, "chain is end_effector")
        q_sub, qdot_sub = self._sub_step(s, q_sub_a, dt)
        arm = self._at_sea_arm(arm, theta_a, dt)  # at sea: within the speed and acceleration limits
        return self._keep_out(self._at_sea(self._emit(dt, arm, q_sub, qdot_sub), q_sub_actual, theta_a), keep_out_from)

    def hold(self, theta_a, dt: float, reason: str = "dead man", *, theta_sub_a=None) -> Command:
        """The robot stays where it is: the last command (or ``theta_a``), velocity zero (the dead man)."""
        dt = self._check_dt(dt)
        theta_a = self._arm_state(theta_a)
        if self._q is None:
            self._q = theta_a.copy()
        if self.sub is not None and self._q_sub is None:
            self._q_sub = self._sub_state(theta_sub_a)
        self.branch_guard.reset()  # a hold stops a change of branch; its evidence must build up again
        arm = {"q": self._q.copy(), "qdot": np.zeros(self.robot.n), "hold": True, "reason": reason}
        q_sub = self._q_sub.copy() if self.sub is not None else None
        qdot_sub = np.zeros(self.sub.n) if self.sub is not None else None
        return self._keep_out(self._emit(dt, arm, q_sub, qdot_sub), self._keep_out_reference(None, None, hold=True))

    # ---- the arm ----------------------------------------------------------------------------------
    def _budget(self, dt: float) -> float:
        budget = self.time_budget if self.time_budget is not None else DEFAULT_BUDGET_FRACTION * dt
        return min(budget, self.solver.time_limit)

    def _position_step(self, s: ControlInput, dt: float) -> dict:
        target = self.mapping.position(s.axis(0, 3))
        target = self._anti_sway_target(target, dt)
        target = self._at_sea_target(target, dt)
        rpy = self.mapping.rpy_w + self.mapping.k_r * s.axis(3, 3) if self._use_rpy(s) else None
        start = time.perf_counter()
        res = self.solver.position(target, q_seed=self._q, rpy=rpy, time_limit=self._budget(dt))
        solve_time = time.perf_counter() - start
        answer = self.robot.clamp(np.where(np.isfinite(res.q), res.q, self._q))
        # The branch guard picks what to move towards: the answer, the best answer near the last command,
        # or a deliberate change of branch (module dhkit.control.branch).
        rotation = rpy_matrix(*rpy) if rpy is not None else None
        weight = self._orientation_weight() if rpy is not None else 0.0
        verdict = self.branch_guard.check(
            self._q, target, answer, cut=res.reason.startswith("time_limit"), max_step=self.robot.velocity_limit * dt,
            rotation=rotation, weight=weight,
        )
        # Then inside the position limits, and no faster than the joints allow (a change of branch slower).
        # The step is scaled as a whole rather than clipped per joint, so the tool keeps its direction.
        wanted = self.robot.clamp(verdict.q)
        limit = self.robot.velocity_limit * verdict.speed
        step = _scale_to_limits((wanted - self._q) / dt, limit) * dt
        q = self.robot.clamp(self._q + step)
        out = {
            "q": q,
            "qdot": (q - self._q) / dt,
            "target": target,
            "rpy": rpy,
            "error": res.error,
            "success": res.success,
            "solve_time_s": solve_time,
            "iterations": res.iterations,
            "guard": verdict.source,
            "wanted": wanted, "speed_limit": limit,  # for the shaping at sea (_at_sea_arm)
        }
        if verdict.source != "solver":
            out["reason"] = verdict.reason
        if verdict.event is not None:
            out["event"], out["event_message"] = verdict.event.event, verdict.event.message
        return out

    def _orientation_weight(self) -> float:
        # the base solver's rule when no weight is given: 1 rad counts like 10 % of the reach
        weight = float(getattr(self.solver, "orientation_weight", 0.0))
        return weight if weight > 0 else 0.1 * self.robot.workspace.reach

    def _velocity_step(self, s: ControlInput, theta_a: np.ndarray, dt: float) -> dict:
        xdot = self.mapping.velocity(s.axis(0, 3))
        xdot = self._anti_sway_velocity(xdot, dt)
        xdot = self._at_sea_velocity(xdot, theta_a, dt)
        rate = self.mapping.k_w * s.axis(3, 3) if self._use_rpy(s) else np.zeros(3)
        if not (np.any(xdot) or np.any(rate)):  # a released stick stops the robot exactly where it is
            held = self._hold_arm(theta_a, dt, "stick released")
            held["xdot"] = xdot
            return held
        horizon = self._horizon(xdot, dt)
        rpy = None
        if self._use_rpy(s):
            rpy = matrix_rpy(self.robot.fk_batch_transforms(theta_a[None])[0, :3, :3]) + rate * horizon
        start = time.perf_counter()
        res = self.solver.velocity(theta_a, xdot, horizon, rpy=rpy, time_limit=self._budget(dt))
        solve_time = time.perf_counter() - start
        qdot = (
            np.where(np.isfinite(res.qdot), res.qdot, 0.0) if res.qdot is not None else np.zeros(self.robot.n)
        )
        qdot = _scale_to_limits(qdot, self.robot.velocity_limit)
        # The velocity guard: the tool moves as commanded or less, consecutive commands within one tick of
        # joint motion; else a damped step, a slide along the boundary or a hold (dhkit.control.velocity_guard).
        verdict = self.velocity_guard.check(
            theta_a, self.robot.clamp(theta_a + qdot * dt), xdot, dt, q_prev=self._q,
            rotation=rpy_matrix(*rpy) if rpy is not None else None,
            weight=self._orientation_weight() if rpy is not None else 0.0, turn=dt / horizon,
        )
        q = verdict.q
        target = self.robot.fk_batch(theta_a[None])[0] + xdot * dt
        out = {
            "q": q,
            "qdot": (q - theta_a) / dt,
            "target": target,
            "xdot": xdot,
            "rpy": rpy,
            "error": res.error,
            "success": res.success,
            "solve_time_s": solve_time,
            "iterations": res.iterations,
            "guard": verdict.source,
        }
        if verdict.reason:
            out["reason"] = verdict.reason
        if verdict.event is not None:
            out["event"], out["event_message"] = verdict.event.event, verdict.event.message
        return out

    def _horizon(self, xdot: np.ndarray, dt: float) -> float:
        """How far ahead [s] the velocity solve looks.

        The solvers stop as soon as the target is within their tolerance, so a slow stick whose step
        ``|xdot| dt`` is below the tolerance would never move the robot. Solving for a point a few
        tolerances ahead along ``xdot`` and dividing by that horizon gives the same direction and speed.
        """
        speed = float(np.linalg.norm(xdot))
        tolerance = float(getattr(self.solver, "tolerance", 1e-3))
        if speed == 0.0:
            return dt
        return float(np.clip(HORIZON_STEPS * tolerance / speed, dt, max(dt, MAX_HORIZON)))

    def _hold_arm(self, theta_a: np.ndarray, dt: float, reason: str) -> dict:
        # Velocity mode stops where the robot is; position mode stays where it was last told to be.
        q = stream_limit(theta_a, theta_a, self._q, self.robot.velocity_limit * dt)[0] if self.mode == "velocity" \
            else self._q.copy()  # velocity mode: theta_a, or as near as one tick from the last command gets
        return {"q": q, "qdot": np.zeros(self.robot.n), "hold": True, "reason": reason}

    def _use_rpy(self, s: ControlInput) -> bool:
        return self.orientation and s.has_orientation

    # ---- the end-effector sub-chain -----------------------------------------------------------------
    def _sub_step(self, s: ControlInput, q_sub_a, dt: float):
        if self.sub is None:
            return None, None
        driven = s.sub is not None or self.chain == "end_effector"
        v = np.zeros(self.sub.n)
        if s.sub is not None:
            v[: min(self.sub.n, s.sub.size)] = s.sub[: self.sub.n]
        if self.chain == "end_effector":
            v += np.array([s.axes[i] if i < s.axes.size else 0.0 for i in self.sub_axes])
        v = np.clip(v, -1.0, 1.0)
        limit = self.sub.velocity_limit
        if self.mode == "position":
            wanted = self._q_sub if not driven else self.mapping.sub_center + self.mapping.sub_span * v
            step = np.clip(wanted - self._q_sub, -limit * dt, limit * dt)
            q = np.clip(self._q_sub + step, self.sub.lower, self.sub.upper)
            return q, (q - self._q_sub) / dt
        qdot = np.clip(self.mapping.sub_speed * v, -limit, limit)
        q = np.clip(q_sub_a + qdot * dt, self.sub.lower, self.sub.upper)
        return q, (q - q_sub_a) / dt

    # ---- helpers ----------------------------------------------------------------------------------
    def _apply_switches(self, s: ControlInput) -> None:
        """Buttons toggle on their rising edge; explicit ``mode``/``chain`` fields set outright."""
        previous, self._buttons = self._buttons, s.buttons

        def rising(i: int) -> bool:
            return s.button(i) and not (i < len(previous) and previous[i])

        if rising(self.mode_button):
            self.mode = "velocity" if self.mode == "position" else "position"
        if rising(self.chain_button) and self.sub is not None:
            self.chain = "end_effector" if self.chain == "arm" else "arm"
        if s.mode is not None:
            self.mode = s.mode
        if s.chain is not None and (self.sub is not None or s.chain == "arm"):
            self.chain = s.chain

    def _emit(self, dt: float, arm: dict, q_sub, qdot_sub) -> Command:
        self._q = arm["q"]
        if q_sub is not None:
            self._q_sub = q_sub
        self._seq += 1
        self._t += dt
        position = self.robot.fk_batch(arm["q"][None])[0]
        return Command(
            seq=self._seq,
            t=self._t,
            dt=dt,
            mode=self.mode,
            chain=self.chain,
            q=_readonly(arm["q"]),
            qdot=_readonly(arm["qdot"]),
            position=_readonly(position),
            target=_readonly(arm.get("target")),
            xdot=_readonly(arm.get("xdot")),
            rpy=_readonly(arm.get("rpy")),
            q_sub=_readonly(q_sub),
            qdot_sub=_readonly(qdot_sub),
            error=arm.get("error"),
            success=arm.get("success"),
            solver=self.solver.name if "error" in arm else None,
            solve_time_s=arm.get("solve_time_s", 0.0),
            iterations=arm.get("iterations", 0),
            hold=arm.get("hold", False),
            reason=arm.get("reason", ""),
            guard=arm.get("guard", ""),
            event=arm.get("event"),
            event_message=arm.get("event_message", ""),
        )

    def _check_dt(self, dt: float) -> float:
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidParameterError(f"dt must be a finite value > 0 s, got {dt}")
        return dt

    def _arm_state(self, theta_a) -> np.ndarray:
        if theta_a is None:  # no view has reported yet: the robot is where it was last told to be
            return self._q.copy() if self._q is not None else self.robot.home.copy()
        return self.robot.clamp(self.robot.check_q(theta_a))

    def _sub_state(self, theta_sub_a) -> np.ndarray:
        if theta_sub_a is None:
            if self._q_sub is not None:
                return self._q_sub.copy()
            return self.mapping.sub_center.copy()
        arr = np.asarray(theta_sub_a, dtype=float)
        if arr.shape != (self.sub.n,) or not np.all(np.isfinite(arr)):
            raise InvalidConfigurationError(
                f"theta_sub_a must be {self.sub.n} finite values, got {arr.tolist()}"
            )
        return np.clip(arr, self.sub.lower, self.sub.upper)

    # ---- at sea: the hook into dhkit.control.compensation (earth frame, heave compensation) -----------
    compensation = None  # a Compensator while at sea (set_compensation)
    _sea_q_sub = None  # the last compensated winch command
    _sea_theta = None  # the arm's joints measured on the last tick
    _sea_q_last = None  # the arm's command before this tick's
    _sea_seq = -1  # the seq the last shaped command was emitted with
    _sea_fresh = False

    def set_compensation(self, compensator) -> None:
        """Compensate the vessel's motion with ``compensator`` (a :class:`~dhkit.control.compensation.Compensator`,
        or None to stop); feed it poses with :meth:`receive_vessel`."""
        self.compensation = compensator
        self._sea_q_sub = None
        self._sea_seq = -1

    def receive_vessel(self, vessel) -> None:
        """A vessel pose (``VesselState``: pose (6,), velocity (6,)) from the MRU, received now."""
        if self.compensation is not None:
            self.compensation.update(vessel, self._t)

    def _at_sea_target(self, target, dt):
        if self.compensation is None:
            return target
        return self.compensation.target(target, self._t, dt)

    def _at_sea_velocity(self, xdot, theta_a, dt):
        if self.compensation is None:
            return xdot
        x_a = self.robot.fk_batch(theta_a[None])[0]
        return self.compensation.velocity(xdot, x_a, self._t, dt)

    def _operator_rope(self, q_sub_a):
        if self.compensation is None or q_sub_a is None or self.mode != "velocity":
            return q_sub_a
        out = np.array(q_sub_a, dtype=float)
        out[0] -= self.compensation.winch_offset
        return np.clip(out, self.sub.lower, self.sub.upper)

    def _at_sea_arm(self, arm, theta_a, dt):
        """The arm's command shaped within its joints' speed and acceleration limits (Compensator.shape_arm)."""
        self._sea_q_last = None if self._q is None else self._q.copy()
        comp = self.compensation
        if comp is None:
            return arm
        self._sea_fresh = self._sea_seq == self._seq  # no hold (or other command) since the last shaped one
        self._sea_seq = self._seq + 1
        return comp.shape_arm(arm, self._q, theta_a, self.mode, dt, fresh=self._sea_fresh)

    def _at_sea(self, cmd, q_sub_actual, theta_a):
        """The emitted command with heave compensation on the winch (its first joint), within its limits.

        The winch holds the hook against where the arm will be at the end of the tick: the shaped command
        (which the joints can follow), plus the tracking error measured now; so it also takes up the
        vertical motion the arm's own limits leave over."""
        comp = self.compensation
        if comp is None:
            return cmd
        import dataclasses

        now, changes = cmd.t - cmd.dt, {}
        if self.sub is not None and cmd.q_sub is not None:
            rope_op = float(cmd.q_sub[0])
            arm_next = np.array(cmd.q, dtype=float)
            if self.mode == "position" and self._sea_q_last is not None:
                arm_next = self.robot.clamp(arm_next + (theta_a - self._sea_q_last))
            wanted = comp.winch(rope_op, arm_next, now, cmd.dt)
            ref = q_sub_actual if self.mode == "velocity" or self._sea_q_sub is None else self._sea_q_sub
            q_sub = np.array(cmd.q_sub, dtype=float)
            qdot_sub = np.array(cmd.qdot_sub, dtype=float)
            q_sub[0], qdot_sub[0] = comp.shape_winch(float(ref[0]), wanted, cmd.dt,
                                                     fresh=self._sea_fresh and self._sea_q_sub is not None)
            comp.winch_offset = float(q_sub[0] - rope_op)  # what was really applied
            self._sea_q_sub = q_sub
            changes.update(q_sub=_readonly(q_sub), qdot_sub=_readonly(qdot_sub))
        self._sea_theta = np.array(theta_a, dtype=float)
        status = comp.status(now)
        if status.state in ("stale", "waiting"):  # the operator must hear it, whatever else the tick says
            changes["reason"] = f"{cmd.reason}; {status.message}" if cmd.reason else status.message
        cmd = dataclasses.replace(cmd, **changes) if changes else cmd
        comp.count(cmd, self.robot.velocity_limit, None if self.sub is None else self.sub.velocity_limit, now,
                   getattr(self.robot, "acceleration_limit", None))
        return cmd

    # ---- anti-sway: the hook into dhkit.control.shaping (input shaping, swing feedback) --------------
    anti_sway = None  # an AntiSway (set_anti_sway); None is the same as "off"

    def set_anti_sway(self, anti_sway) -> None:
        """Shape or damp the tip command with ``anti_sway`` (a :class:`~dhkit.control.shaping.AntiSway`, or
        None); feed it swing measurements with :meth:`receive_swing`. Its output is clamped like any command."""
        self.anti_sway = anti_sway

    def receive_swing(self, swing) -> None:
        """The hook's swing (a :class:`~dhkit.control.shaping.SwingMeasurement`) measured now."""
        if self.anti_sway is not None:
            self.anti_sway.receive_swing(swing, self._t)

    def _anti_sway_rope(self, q_sub_a) -> None:
        if self.anti_sway is not None and q_sub_a is not None and self.sub is not None:
            self.anti_sway.set_rope(float(q_sub_a[0]))

    def _anti_sway_target(self, target, dt):
        return target if self.anti_sway is None else self.anti_sway.target(target, self._t, dt)

    def _anti_sway_velocity(self, xdot, dt):
        return xdot if self.anti_sway is None else self.anti_sway.velocity(xdot, self._t, dt)

    # ---- keep-out zones: the last stage before a command leaves (dhkit.control.keepout) ---------------
    _keep_out_guard = None  # a KeepOutGuard, built on first use from robot.keepout
    _keep_out_zone = None  # the zone the previous command was stopped at
    _keep_out_pending = None  # (event, message) waiting for a tick without another event
    _keep_out_sent = None  # (q, q_sub) of the last command that left
    _keep_out_qdot = None  # its qdot

    @property
    def keep_out(self):
        """The :class:`~dhkit.control.keepout.KeepOutGuard` of the robot's zones (falsy without zones)."""
        if self._keep_out_guard is None:
            from dhkit.control.keepout import KeepOutGuard

            self._keep_out_guard = KeepOutGuard(self.robot)
        return self._keep_out_guard

    def _keep_out_reference(self, theta_a, q_sub_actual, hold: bool = False):
        """Where this tick's step starts: the last command that left (position mode, and a hold), else the
        measured joints (velocity mode)."""
        if not self.keep_out:
            return None
        if self.mode == "position" or hold:
            if self._keep_out_sent is not None:
                return self._keep_out_sent
            return self._q.copy(), None if self._q_sub is None else self._q_sub.copy()
        return theta_a.copy(), None if q_sub_actual is None else np.array(q_sub_actual, dtype=float)

    def _keep_out(self, cmd, start):
        """``cmd`` stopped at the first keep-out zone on the straight joint motion from ``start``; the stop
        (and the end of one) announced as ``keepout_stop`` / ``keepout_clear`` events."""
        if start is None:
            return cmd
        import dataclasses

        q_ref, sub_ref = start
        verdict = self.keep_out.check(q_ref, cmd.q, sub_ref, cmd.q_sub, dt=cmd.dt, qdot_prev=self._keep_out_qdot)
        changes = {}
        if verdict.stopped or verdict.slowed:  # cut at a zone, or slowed to brake before one in time
            q = np.array(verdict.q, dtype=float)
            changes.update(q=_readonly(q), qdot=_readonly((q - q_ref) / cmd.dt), keepout=verdict.zone,
                           position=_readonly(self.robot.fk_batch(q[None])[0]))
            changes["reason"] = f"{cmd.reason}; {verdict.message}" if cmd.reason else verdict.message
            self._q = q
            if verdict.q_sub is not None and cmd.q_sub is not None:
                q_sub = np.array(verdict.q_sub, dtype=float)
                changes.update(q_sub=_readonly(q_sub), qdot_sub=_readonly((q_sub - sub_ref) / cmd.dt))
                if self.compensation is not None and self._sea_q_sub is not None:
                    self.compensation.winch_offset += float(q_sub[0] - cmd.q_sub[0])
                    self._sea_q_sub = q_sub
                self._q_sub = q_sub
        if verdict.stopped:
            if verdict.zone != self._keep_out_zone:
                self._keep_out_pending = ("keepout_stop", verdict.message)
        elif self._keep_out_zone is not None:
            self._keep_out_pending = ("keepout_clear", f"clear of keep-out zone '{self._keep_out_zone}'; moving again")
        self._keep_out_zone = verdict.zone
        if self._keep_out_pending is not None and cmd.event is None:
            changes["event"], changes["event_message"] = self._keep_out_pending
            self._keep_out_pending = None
        cmd = dataclasses.replace(cmd, **changes) if changes else cmd
        self._keep_out_sent = (np.array(cmd.q), None if cmd.q_sub is None else np.array(cmd.q_sub))
        self._keep_out_qdot = np.array(cmd.qdot, dtype=float)
        return cmd


def _scale_to_limits(qdot: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``qdot`` scaled down uniformly until every joint is within its limit (keeps the tool's direction)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(limit > 0, np.abs(qdot) / limit, np.where(qdot != 0, np.inf, 0.0))
    worst = float(ratio.max()) if ratio.size else 0.0
    out = qdot / worst if worst > 1.0 else qdot
    return np.clip(out, -limit, limit)  # the uniform scaling is exact; the clip only absorbs rounding


__all__ = ["Command", "Controller", "ControlInput", "Mapping", "NEUTRAL"]
