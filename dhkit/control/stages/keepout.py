"""The keep-out stage: the last before the commit; no command inside a keep-out zone, no step through one.

It wraps :class:`~dhkit.control.keepout.KeepOutGuard` (the cut at the first zone on the straight joint
motion, the braking envelope) and announces a stop, and the end of one, as ``keepout_stop`` /
``keepout_clear`` events on the first tick that carries no other event.
"""

from __future__ import annotations

import numpy as np

from dhkit.control.stages import Setup, SetupStage
from dhkit.control.tick import Tick, join


class KeepOutStage(SetupStage):
    """The step from where it starts (the last command that left, in position mode and on a hold; else the
    measured joints) to the tick's command, stopped at the first zone or slowed to brake before one. A cut
    shortens the step along its straight line (arm and sub-chain at the same fraction); at sea the winch's
    compensation is booked as cut too. Without zones it does nothing. State: the zone the last command was
    stopped at, an event waiting to be announced, and the last command that left (joints and velocity)."""

    name = "keep_out"

    def __init__(self, setup: Setup):
        super().__init__(setup)
        self._guard = None
        self.reset()

    def reset(self) -> None:
        self.zone: str | None = None  # the zone the previous command was stopped at
        self.pending: tuple[str, str] | None = None  # (event, message) waiting for a tick without another event
        self.sent: tuple[np.ndarray, np.ndarray | None] | None = None  # (q, q_sub) of the last command that left
        self.sent_qdot: np.ndarray | None = None  # its qdot

    @property
    def guard(self):
        """The :class:`~dhkit.control.keepout.KeepOutGuard` of the robot's zones (falsy without zones)."""
        if self._guard is None:
            from dhkit.control.keepout import KeepOutGuard

            self._guard = KeepOutGuard(self.setup.robot)
        return self._guard

    def start(self, tick: Tick) -> tuple[np.ndarray, np.ndarray | None]:
        """Where this tick's step starts: the last command that left (position mode, and a hold), else the
        measured joints (velocity mode)."""
        if tick.mode == "position" or tick.source == "hold":
            if self.sent is not None:
                return self.sent
            return tick.q_last.copy(), None if tick.q_sub_last is None else tick.q_sub_last.copy()
        return tick.theta_a.copy(), None if tick.sub_actual is None else np.array(tick.sub_actual, dtype=float)

    def run(self, tick: Tick) -> Tick:
        if not self.guard:
            return tick
        q_ref, sub_ref = self.start(tick)
        verdict = self.guard.check(q_ref, tick.q, sub_ref, tick.q_sub, dt=tick.dt, qdot_prev=self.sent_qdot)
        changes = {}
        if verdict.stopped or verdict.slowed:  # cut at a zone, or slowed to brake before one in time
            q = np.array(verdict.q, dtype=float)
            changes.update(q=q, qdot=(q - q_ref) / tick.dt, keepout=verdict.zone,
                           reason=join(tick.reason, verdict.message))
            if verdict.q_sub is not None and tick.q_sub is not None:
                q_sub = np.array(verdict.q_sub, dtype=float)
                changes.update(q_sub=q_sub, qdot_sub=(q_sub - sub_ref) / tick.dt, q_sub_operator=q_sub)
                if self.setup.compensation is not None and tick.winch_q_sub is not None:
                    changes.update(winch_offset=tick.winch_offset + float(q_sub[0] - tick.q_sub[0]),
                                   winch_q_sub=q_sub)
        if verdict.stopped:
            if verdict.zone != self.zone:
                self.pending = ("keepout_stop", verdict.message)
        elif self.zone is not None:
            self.pending = ("keepout_clear", f"clear of keep-out zone '{self.zone}'; moving again")
        self.zone = verdict.zone
        if self.pending is not None and tick.event is None:
            changes["event"], changes["event_message"] = self.pending
            self.pending = None
        tick = tick.replace(**changes)
        self.sent = (np.array(tick.q, dtype=float), None if tick.q_sub is None else np.array(tick.q_sub, dtype=float))
        self.sent_qdot = np.array(tick.qdot, dtype=float)
        return tick


__all__ = ["KeepOutStage"]
