"""One control step of the paper's loop (its Fig. 1), with no sockets: input vector -> joint command.

A tick is a pipeline. ``Controller.step(s, theta_a, dt)`` (an input) and ``Controller.hold(theta_a, dt)``
(the dead man, no input) each make a :class:`~dhkit.control.tick.Tick` (the source), hand it through
``self.stages`` in the one order :data:`STAGES` and end in one commit that books the controller's memory
(the last command ``_q``, ``_q_sub``, the winch's compensation) and makes the :class:`Command`:

==============  ==============================================================================================
``input``       the input ``s`` scaled by the :class:`Mapping` (eq. 1 or 2): target ``x_ds`` or velocity ``xdot_ds``
``anti_sway``   the tip command shaped or damped against the hook's swing (:mod:`dhkit.control.shaping`)
``sea_target``  at sea: the earth-frame target in the moving base frame (:mod:`dhkit.control.compensation`)
``solve``       the solver's ``position`` (eq. 3) or ``velocity`` (eq. 4), within the tick's time budget;
                where nothing is solved (a hold, the chain on the end effector, a released stick) the arm holds
``guard``       the :class:`~dhkit.control.branch.BranchGuard` (position mode: the arm stays on its branch; a
                change of branch is a deliberate, slower move announced by ``Command.event``) or the
                :class:`~dhkit.control.velocity_guard.VelocityGuard` (velocity mode: the tool moves at most the
                commanded step + 1 mm, never more than 90 deg off it, else a damped step, a slide or a hold)
``speed``       position mode: the step scaled as a whole into the joints' speed limits (keeps its direction)
``sub_chain``   the end-effector sub-chain's joints (the winch) from their axes
``shaping``     fixed ground, a robot with jerk limits: arm and sub-chain within speed, acceleration AND jerk
                (:mod:`dhkit.control.jerk`, ruckig; a hold brakes within them); else nothing
``sea_shaping`` at sea: the arm within its speed AND acceleration (and jerk) limits (a hold is not shaped
                without jerk limits; with them it brakes)
``winch``       at sea: heave compensation on the winch, against where the arm will be; the MRU's status
``keep_out``    no command inside a keep-out zone, no step through one (:mod:`dhkit.control.keepout`)
==============  ==============================================================================================

Each stage (:mod:`dhkit.control.stages`) owns its state and has ``reset()``; ``reset()`` and ``sync()``
reset every stage. A stage never writes into an earlier one or the controller's memory: only the commit
does. The server, the reports and the tests all use this same step.

Guarantees of every :class:`Command` (the property the tests check over every solver):

- ``lower <= q <= upper`` and ``|qdot| <= velocity_limit`` (the same for the sub-chain);
- ``|q - q_ref| <= velocity_limit * dt``, where ``q_ref`` is the previous command (both modes) and, in
  velocity mode, also ``theta_a``, so a command is always reachable within one tick.
- a robot with jerk limits (``jerk`` in the robot file): the command stream's speed, its change per tick
  and that change's change stay within the speed, acceleration and jerk limits (on fixed ground and at sea,
  holds included: a hold brakes), except where the keep-out stage cuts a step.
- with ``<keepout>`` zones in the robot file: no command inside a zone, no step through one from a clear
  start (the last stage cuts it and names the zone in ``Command.keepout``).
"""

from __future__ import annotations

import numpy as np

from dhkit.control.mapping import CHAINS, MODES, NEUTRAL, ControlInput, Mapping
from dhkit.control.stages import Setup
from dhkit.control.stages.command import AntiSwayStage, InputStage, SeaTargetStage
from dhkit.control.stages.keepout import KeepOutStage
from dhkit.control.stages.sea import SeaShapingStage, WinchStage
from dhkit.control.stages.shaping import ShapingStage
from dhkit.control.stages.solve import GuardStage, SolveStage, SpeedStage
from dhkit.control.stages.subchain import SubChainStage
from dhkit.control.tick import Command, Tick, readonly
from dhkit.errors import InvalidConfigurationError, InvalidParameterError

STAGES = ("input", "anti_sway", "sea_target", "solve", "guard", "speed", "sub_chain", "shaping", "sea_shaping",
          "winch", "keep_out")  # the order of a tick's stages; then the commit
_STAGE_TYPES = (InputStage, AntiSwayStage, SeaTargetStage, SolveStage, GuardStage, SpeedStage, SubChainStage,
                ShapingStage, SeaShapingStage, WinchStage, KeepOutStage)


class Controller:
    """The control logic the server runs each tick: the stages (:data:`STAGES`), the mode, the chain, the
    button edges and the memory of the last command.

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
        mapping = mapping if mapping is not None else Mapping.for_robot(robot)
        self._check_mapping(mapping)
        self.mode = mode
        self.sub = robot.end_effector
        self.chain = chain if self.sub is not None else "arm"
        self.mode_button, self.chain_button = int(mode_button), int(chain_button)
        m = self.sub.n if self.sub is not None else 0
        sub_axes = tuple(sub_axes) if sub_axes is not None else tuple((2, 1, 0, 3, 4, 5)[:m])
        if len(sub_axes) != m:
            raise InvalidParameterError(f"sub_axes has {len(sub_axes)} entries; the sub-chain has {m} joints")
        self.setup = Setup(robot, solver, mapping, robot.n >= 6 if orientation is None else bool(orientation),
                           time_budget, sub_axes)
        self.stages = tuple(kind(self.setup) for kind in _STAGE_TYPES)
        assert tuple(stage.name for stage in self.stages) == STAGES
        self.reset()

    # ---- the setup (read by the stages) ----------------------------------------------------------------
    solver = property(lambda self: self.setup.solver, doc="The :class:`~dhkit.solvers.base.Solver`.")
    mapping = property(lambda self: self.setup.mapping, doc="The :class:`Mapping` (see :meth:`set_mapping`).")
    orientation = property(lambda self: self.setup.orientation, doc="The input drives the orientation.")
    time_budget = property(lambda self: self.setup.time_budget, doc="[s] the solver's time per step (None: dt/2).")
    sub_axes = property(lambda self: self.setup.sub_axes, doc="The axes that drive the sub-chain (end_effector).")
    compensation = property(lambda self: self.setup.compensation, doc="The Compensator at sea (or None).")
    anti_sway = property(lambda self: self.setup.anti_sway, doc="The AntiSway (or None: off).")

    def stage(self, name: str):
        """The stage called ``name`` (one of :data:`STAGES`)."""
        return self.stages[STAGES.index(name)]

    @property
    def branch_guard(self):
        """The position mode's :class:`~dhkit.control.branch.BranchGuard` (the guard stage's)."""
        return self.stage("guard").branch

    @branch_guard.setter
    def branch_guard(self, guard) -> None:
        self.stage("guard").branch = guard

    @property
    def velocity_guard(self):
        """The velocity mode's :class:`~dhkit.control.velocity_guard.VelocityGuard` (the guard stage's)."""
        return self.stage("guard").velocity

    @velocity_guard.setter
    def velocity_guard(self, guard) -> None:
        self.stage("guard").velocity = guard

    @property
    def keep_out(self):
        """The :class:`~dhkit.control.keepout.KeepOutGuard` of the robot's zones (falsy without zones)."""
        return self.stage("keep_out").guard

    # ---- state ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the last command, the button state, the solver's warm start and every stage's state."""
        self._q: np.ndarray | None = None
        self._q_sub: np.ndarray | None = None
        self._winch_q_sub: np.ndarray | None = None  # the last compensated winch command (at sea)
        self._buttons: tuple[bool, ...] = ()
        self._seq = 0
        self._t = 0.0
        self.solver.reset()
        self._reset_stages()

    def _reset_stages(self) -> None:
        for stage in self.stages:
            stage.reset()

    def warm_up(self) -> None:
        """Solve a few targets (easy, far, unreachable) so that lazily built solver caches (sample
        tables, a memetic archive) are built now rather than on the first ticks, and the keep-out checks compiled
        (:func:`dhkit.model.keepout_arrays.warm_up`); then reset."""
        self.keep_out  # noqa: B018 - the guard is built (and its checks compiled) now, not on the first tick
        ws = self.robot.workspace
        for target in (self.mapping.x_w, ws.upper, ws.lower, ws.center):
            self.solver.position(target, q_seed=self.robot.home, time_limit=self.solver.time_limit)
        self.reset()

    def sync(self, theta_a, theta_sub_a=None) -> None:
        """Resume from the robot's actual state (a view (re)connected): the next command starts there, every
        stage starts afresh (the solver keeps its warm start; the next solve is seeded with ``theta_a``)."""
        self._q = self.robot.clamp(self.robot.check_q(theta_a))
        self._winch_q_sub = None
        self._reset_stages()
        if self.sub is not None:
            self._q_sub = self._sub_state(theta_sub_a)

    @property
    def last_q(self) -> np.ndarray | None:
        """The last commanded arm joints ``(n,)``, or ``None`` before the first step."""
        return None if self._q is None else self._q.copy()

    def set_mapping(self, mapping: Mapping) -> None:
        """Change the scaling at run time (takes effect on the next step)."""
        self._check_mapping(mapping)
        self.setup.mapping = mapping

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

    # ---- at sea, anti-sway: what the stages use, and what their sensors report ---------------------------
    def set_compensation(self, compensator) -> None:
        """Compensate the vessel's motion with ``compensator`` (a :class:`~dhkit.control.compensation.Compensator`,
        or None to stop); feed it poses with :meth:`receive_vessel`. The winch and the arm's shaper start
        again (from the measured rope and from rest)."""
        self.setup.compensation = compensator
        self._winch_q_sub = None
        self.stage("sea_shaping").attach(compensator)

    def receive_vessel(self, vessel) -> None:
        """A vessel pose (``VesselState``: pose (6,), velocity (6,)) from the MRU, received now."""
        if self.compensation is not None:
            self.compensation.update(vessel, self._t)

    def set_anti_sway(self, anti_sway) -> None:
        """Shape or damp the tip command with ``anti_sway`` (a :class:`~dhkit.control.shaping.AntiSway`, or
        None); feed it swing measurements with :meth:`receive_swing`. Its output is clamped like any command."""
        self.setup.anti_sway = anti_sway

    def receive_swing(self, swing) -> None:
        """The hook's swing (a :class:`~dhkit.control.shaping.SwingMeasurement`) measured now."""
        if self.anti_sway is not None:
            self.anti_sway.receive_swing(swing, self._t)

    # ---- one tick: a source, the stages, the commit ------------------------------------------------------
    def step(self, s, theta_a, dt: float, *, theta_sub_a=None) -> Command:
        """One tick: input ``s`` (:class:`ControlInput` or axes ``(k,)``), actual joints ``theta_a`` (n,)."""
        s = ControlInput.coerce(s)
        dt = self._check_dt(dt)
        theta_a = self._arm_state(theta_a)
        self._apply_switches(s)
        if self._q is None:
            self._q = theta_a.copy()
        sub_actual = self._sub_state(theta_sub_a) if self.sub is not None else None
        sub_operator = self._operator_rope(sub_actual)  # at sea, velocity mode: less the heave compensation
        if self.sub is not None and self._q_sub is None:
            self._q_sub = sub_operator.copy()
        return self._run(self._tick("input", dt, theta_a, s=s, sub_actual=sub_actual, sub_operator=sub_operator))

    def hold(self, theta_a, dt: float, reason: str = "dead man", *, theta_sub_a=None) -> Command:
        """The robot stays where it is: the last command (or ``theta_a``), velocity zero (the dead man)."""
        dt = self._check_dt(dt)
        theta_a = self._arm_state(theta_a)
        if self._q is None:
            self._q = theta_a.copy()
        if self.sub is not None and self._q_sub is None:
            self._q_sub = self._sub_state(theta_sub_a)
        return self._run(self._tick("hold", dt, theta_a, hold=True, reason=reason))

    def _tick(self, source: str, dt: float, theta_a: np.ndarray, **context) -> Tick:
        comp = self.compensation
        return Tick(source=source, seq=self._seq + 1, t=self._t, dt=dt, mode=self.mode, chain=self.chain,
                    theta_a=theta_a, q_last=self._q, q_sub_last=self._q_sub, winch_q_sub=self._winch_q_sub,
                    winch_offset=0.0 if comp is None else comp.winch_offset, **context)

    def _run(self, tick: Tick) -> Command:
        for stage in self.stages:
            tick = stage.run(tick)
        return self._commit(tick)

    def _commit(self, tick: Tick) -> Command:
        """The tick's end: the controller's memory booked (the only place it changes during a tick) and the
        :class:`Command` made."""
        self._q = tick.q
        if tick.q_sub_operator is not None:
            self._q_sub = tick.q_sub_operator
        self._winch_q_sub = tick.winch_q_sub
        if self.compensation is not None:
            self.compensation.winch_offset = tick.winch_offset
        self._seq = tick.seq
        self._t = tick.t + tick.dt
        return Command(
            seq=tick.seq, t=self._t, dt=tick.dt, mode=tick.mode, chain=tick.chain,
            q=readonly(tick.q), qdot=readonly(tick.qdot), position=readonly(self.robot.fk_batch(tick.q[None])[0]),
            target=readonly(tick.target), xdot=readonly(tick.xdot), rpy=readonly(tick.rpy),
            q_sub=readonly(tick.q_sub), qdot_sub=readonly(tick.qdot_sub), error=tick.error, success=tick.success,
            solver=self.solver.name if tick.solved else None, solve_time_s=tick.solve_time_s,
            iterations=tick.iterations, hold=tick.hold, reason=tick.reason, guard=tick.guard, event=tick.event,
            event_message=tick.event_message, keepout=tick.keepout,
        )

    # ---- the source's helpers --------------------------------------------------------------------------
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

    def _operator_rope(self, sub_actual):
        """The operator's rope: at sea in velocity mode, the measured one less the winch's compensation."""
        if self.compensation is None or sub_actual is None or self.mode != "velocity":
            return sub_actual
        out = np.array(sub_actual, dtype=float)
        out[0] -= self.compensation.winch_offset
        return np.clip(out, self.sub.lower, self.sub.upper)


__all__ = ["STAGES", "Command", "Controller", "ControlInput", "Mapping", "NEUTRAL"]
