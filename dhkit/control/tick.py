"""The values of one control tick: the frozen ``Tick`` that crosses the controller's stages, and its ``Command``.

A :class:`Tick` is made by a source (:meth:`Controller.step <dhkit.control.controller.Controller.step>` from
an input, :meth:`~dhkit.control.controller.Controller.hold` from a hold), handed through every stage in
:data:`dhkit.control.controller.STAGES`, each returning a new one (``tick.replace(...)``), and turned into
the :class:`Command` by the controller's commit. A stage never writes into an array of the tick: it
replaces it. Units are SI: joints [rad] or [m] (prismatic, the rope), positions [m], times [s].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dhkit.control.mapping import ControlInput

SOURCES = ("input", "hold")


@dataclass(frozen=True)
class Tick:
    """What one tick knows so far. Shapes: arm joints ``(n,)``, sub-chain joints ``(m,)`` (None without one).

    The context, set by the source and read by the stages: ``source`` (``input`` or ``hold``), ``seq``
    (this command's number), ``t`` [s] the controller time at the tick's start (the time the command is
    for is ``t + dt``), ``dt`` [s], ``mode``, ``chain``, ``s`` the input (None on a hold), ``theta_a`` the
    measured arm joints, ``q_last`` the last command (``theta_a`` on the first tick), ``sub_actual`` the
    measured sub-chain joints, ``sub_operator`` those less the heave compensation (velocity mode at sea:
    the operator's own rope), ``q_sub_last`` the last sub-chain command the operator made, and the
    controller's at-sea memory ``winch_offset`` [m] and ``winch_q_sub`` (the last compensated winch command).
    """

    source: str
    seq: int
    t: float  # [s]
    dt: float  # [s]
    mode: str
    chain: str
    theta_a: np.ndarray
    q_last: np.ndarray
    s: ControlInput | None = None
    sub_actual: np.ndarray | None = None
    sub_operator: np.ndarray | None = None
    q_sub_last: np.ndarray | None = None
    # ---- what the tool is asked (the input stage, then anti-sway and the at-sea target) --------------
    target: np.ndarray | None = None  # (3,) [m] x_ds (position mode); velocity mode: FK(theta_a) + xdot dt
    xdot: np.ndarray | None = None  # (3,) [m/s] xdot_ds (velocity mode)
    rpy: np.ndarray | None = None  # (3,) [rad] orientation target (orientation on)
    rate: np.ndarray | None = None  # (3,) [rad/s] the orientation's rate (velocity mode)
    orientation: bool = False  # the input drives the orientation
    # ---- the solver's answer (the solve stage) ----------------------------------------------------------
    answer: np.ndarray | None = None  # (n,) the joints the answer moves to, within the position limits
    #                                   (velocity mode: theta_a + its qdot dt, qdot within the speed limits)
    cut: bool = False  # the solver stopped at its time limit
    horizon: float | None = None  # [s] how far ahead the velocity solve looked
    solved: bool = False  # the solver ran this tick (the command names it)
    error: float | None = None  # [m] |target - FK(solver's q)|
    success: bool | None = None
    solve_time_s: float = 0.0
    iterations: int = 0
    # ---- what the guard chose (position mode: the speed stage takes it from there) ------------------------
    wanted: np.ndarray | None = None  # (n,) the joints to move towards
    speed_limit: np.ndarray | None = None  # (n,) [rad/s | m/s] the joints' speed for that move
    # ---- the command ----------------------------------------------------------------------------------
    q: np.ndarray | None = None
    qdot: np.ndarray | None = None
    q_sub: np.ndarray | None = None
    qdot_sub: np.ndarray | None = None
    q_sub_operator: np.ndarray | None = None  # (m,) the sub-chain command before heave compensation:
    #                                           what the controller remembers as its last one
    sub_wanted: np.ndarray | None = None  # (m,) position mode: where the sub-chain's axes ask it to go
    hold: bool = False
    reason: str = ""
    guard: str = ""
    event: str | None = None
    event_message: str = ""
    keepout: str | None = None
    # ---- at sea ---------------------------------------------------------------------------------------
    shaped_fresh: bool = False  # the arm shaper went on from the last command (no hold in between)
    winch_offset: float = 0.0  # [m] rope the heave compensation adds (the controller remembers it)
    winch_q_sub: np.ndarray | None = None  # (m,) the compensated winch command (the winch's next start)

    def replace(self, **changes) -> Tick:
        """A new tick with ``changes`` (field names); this one is unchanged. (A copy of the fields rather than
        ``dataclasses.replace``, whose call of ``__init__`` with every field costs more than a stage's work.)"""
        unknown = changes.keys() - _FIELDS
        if unknown:
            raise TypeError(f"Tick has no field {', '.join(sorted(unknown))}")
        new = object.__new__(Tick)
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        return new


_FIELDS = frozenset(f.name for f in dataclasses.fields(Tick))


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
    ``branch_changed``, ``velocity_guard``, ``velocity_guard_clear``, ``keepout_stop``, ``keepout_clear``)
    and ``event_message`` are for a status message.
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
    event: str | None = None  # branch_change(d), velocity_guard(_clear), keepout_stop/_clear: a status event
    event_message: str = ""
    keepout: str | None = None  # the keep-out zone this command was stopped at (None: not stopped)


def readonly(arr: np.ndarray | None) -> np.ndarray | None:
    """A read-only float copy of ``arr`` (None stays None)."""
    if arr is None:
        return None
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


def join(reason: str, message: str) -> str:
    """``reason`` with ``message`` added (``"a; b"``)."""
    return f"{reason}; {message}" if reason else message


__all__ = ["SOURCES", "Command", "Tick", "join", "readonly"]
