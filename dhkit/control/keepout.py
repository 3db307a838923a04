"""The controller's last stage: no command inside a keep-out zone, no step through one.

The stage sees the step the controller is about to emit, from ``q_ref`` (the previous command in position
mode, the measured joints in velocity mode; with the sub-chain's joints alongside) to ``q_new``, after the
limits, the branch guard, the heave compensation and the anti-sway have had their say. It samples the
straight joint motion (:meth:`dhkit.model.keepout.KeepOut.path_penetration`: no point of the robot moves
more than ``max_step`` between samples) and lets it through up to the first sample where the summed
penetration (capsules inflated by ``margin``) grows above the least it has been so far on this step:

- from a clear start, that is the first contact: the command stops at the last clear sample, ``margin``
  short of the zone, the arm and the sub-chain at the same fraction of their steps (so the command stays
  within every limit the unstopped one met, and within one tick's reach);
- from a start inside a zone (the robot was put there, or the measured joints lag the command), any motion
  that does not go deeper is allowed, so the robot can always be driven out the way it came in;
  going deeper is stopped.

``margin`` defaults to half the sampling step, so that between two clear samples (where a capsule can
penetrate at most half a step) the real capsules never touch a zone. Values crossing the layer are frozen
dataclasses; no sockets, no printing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEEPER_TOL = 1e-6  # [m] of summed penetration: what counts as going deeper (the search's own noise is below)


@dataclass(frozen=True)
class KeepOutVerdict:
    """What the stage lets through. ``q (n,)``, ``q_sub (m,)`` (None without a sub-chain): the command;
    ``s`` in [0, 1] the fraction of the step taken; ``zone`` the zone that stopped it (None: not stopped);
    ``inside`` the zones the start was already in; ``message`` a sentence for the operator."""

    q: np.ndarray
    q_sub: np.ndarray | None
    s: float
    zone: str | None
    inside: tuple[str, ...]
    message: str

    @property
    def stopped(self) -> bool:
        return self.zone is not None


class KeepOutGuard:
    """Stops a commanded step at the first keep-out zone on its way (see the module's docstring)."""

    def __init__(self, robot, margin: float | None = None):
        self.robot = robot
        self.keepout = robot.keepout
        if margin is None:
            margin = 0.5 * self.keepout.max_step if self.keepout else 0.0
        if not (np.isfinite(margin) and margin >= 0):
            from dhkit.errors import InvalidParameterError

            raise InvalidParameterError(f"keep-out margin must be a finite value >= 0 m, got {margin}")
        self.margin = float(margin)

    def __bool__(self) -> bool:
        return bool(self.keepout)

    def check(self, q_ref, q_new, q_sub_ref=None, q_sub_new=None) -> KeepOutVerdict:
        q_ref, q_new = np.asarray(q_ref, dtype=float), np.asarray(q_new, dtype=float)
        with_sub = q_sub_ref is not None and q_sub_new is not None
        sub_ref = None if q_sub_ref is None else np.asarray(q_sub_ref, dtype=float)
        sub_new = None if q_sub_new is None else np.asarray(q_sub_new, dtype=float)
        if not self.keepout:
            return KeepOutVerdict(q_new, sub_new, 1.0, None, (), "")
        s, pen, per_zone = self.keepout.path_penetration(
            q_ref, q_new, sub_ref if with_sub else None, sub_new if with_sub else None, self.margin
        )
        names = self.keepout.names
        inside = tuple(n for n, p in zip(names, per_zone[0]) if p > 0.0)
        least = np.minimum.accumulate(pen)
        deeper = np.flatnonzero(pen[1:] > least[:-1] + DEEPER_TOL)
        if deeper.size == 0:
            return KeepOutVerdict(q_new, sub_new, 1.0, None, inside, "")
        k = int(deeper[0]) + 1  # the first sample that goes deeper; command the one before it
        zone = names[int(np.argmax(per_zone[k] - per_zone[k - 1]))]
        frac = float(s[k - 1])
        q = q_ref + frac * (q_new - q_ref)
        q_sub = sub_new
        if with_sub:
            q_sub = sub_ref + frac * (sub_new - sub_ref)
        where = "stopped before" if not inside else "inside keep-out zone(s) " + ", ".join(inside) + "; stopped at"
        message = f"{where} keep-out zone '{zone}' ({frac:.0%} of the step taken, {self.margin:.3g} m margin)"
        return KeepOutVerdict(q, q_sub, frac, zone, inside, message)


__all__ = ["KeepOutGuard", "KeepOutVerdict"]
