"""The controller's last stage: no command inside a keep-out zone, no step through one.

The stage sees the step the controller is about to emit, from ``q_ref`` (the previous command in position
mode, the measured joints in velocity mode; with the sub-chain's joints alongside) to ``q_new``, after the
limits, the branch guard, the heave compensation and the anti-sway have had their say. It samples the
straight joint motion (:meth:`dhkit.model.geometry.KeepOut.path_penetration`: no point of the robot moves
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

A cut step is a stop within one tick; joints with acceleration limits (the file's ``acceleration``) cannot
follow it: the real crane (and the MuJoCo plant, whose servos honour them) would run on by its braking
distance, ``v^2 / 2a`` per joint (4 degrees of main boom, over a metre at the crane's tip). So on such
a robot a step towards a zone is also slowed to a *braking envelope*, as a crane's slow-down zones do:
its speed is scaled so that the Cartesian distance the robot needs to brake (each joint's braking distance
times its lever, the farthest robot point from its axis, plus the rope's own) fits into the clearance left
to every zone it approaches, ``BRAKING_SHARE`` of the acceleration limits. Moving away from a zone, or
along it, is never slowed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

DEEPER_TOL = 1e-6  # [m] of summed penetration: what counts as going deeper (the search's own noise is below)
BRAKING_SHARE = 0.8  # of the acceleration limits the braking envelope counts on (the plant's servos need some)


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
    slowed: str | None = None  # the zone whose braking envelope slowed the step (not stopped: ``zone`` None)

    @property
    def stopped(self) -> bool:
        return self.zone is not None


def braking_travel(chain, v) -> np.ndarray:
    """Each joint's travel ``(n,)`` while it brakes from speed ``v`` to rest at ``BRAKING_SHARE`` of its
    acceleration limit (0 for a joint without one)."""
    a = BRAKING_SHARE * np.asarray(chain.acceleration_limit, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(a) & (a > 0), v * v / (2.0 * a), 0.0)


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
        if self.keepout:
            self.keepout.warm_up()  # compile the checks now, not on the first tick

    def __bool__(self) -> bool:
        return bool(self.keepout)

    # ---- the braking envelope --------------------------------------------------------------------------
    @cached_property
    def _pad(self) -> float:
        """[m] the braking lever's allowance for the capsules' own thickness."""
        geo = self.keepout.geometry
        return 2.0 * max(geo.arm_radii.max(initial=0.0), geo.hook_radius)

    def braking_distance(self, q, qdot, q_sub=None, qdot_sub=None) -> float:
        """An upper bound [m] of how far any point of the robot moves while its joints brake from ``qdot``
        (and ``qdot_sub``) to rest at ``BRAKING_SHARE`` of their acceleration limits (0 without limits)."""
        robot = self.robot
        d = braking_travel(robot, np.asarray(qdot, dtype=float))
        total = 0.0
        if np.any(d > 0):
            levers = self.keepout.joint_levers(q, q_sub)
            for i in np.flatnonzero(d > 0):
                if robot.revolute[i]:
                    # the braking turn itself may swing the farthest point out: a chord is at most its arc
                    total += float(d[i]) * (float(levers[i]) + self._pad)
                else:
                    total += float(d[i])
        if q_sub is not None and qdot_sub is not None and robot.end_effector is not None:
            total += float(np.sum(braking_travel(robot.end_effector, np.asarray(qdot_sub, dtype=float))))
        return total

    def envelope(self, q_ref, q, dt, q_sub_ref=None, q_sub=None) -> tuple[float, str | None]:
        """``(f, zone)``: the share ``f`` in [0, 1] of the step ``q_ref -> q`` (in ``dt``) that keeps the robot
        able to brake before every zone it approaches, and the zone that set it (None: ``f`` is 1)."""
        if not self.keepout or not dt > 0:
            return 1.0, None
        q_ref, q = np.asarray(q_ref, dtype=float), np.asarray(q, dtype=float)
        with_sub = q_sub_ref is not None and q_sub is not None
        qdot = (q - q_ref) / dt
        qdot_sub = (np.asarray(q_sub, dtype=float) - np.asarray(q_sub_ref, dtype=float)) / dt if with_sub else None
        need = self.braking_distance(q, qdot, q_sub if with_sub else None, qdot_sub)
        if need <= 0.0:
            return 1.0, None
        # only zones closer than the braking distance (plus the margin) can slow the step: farther ones may be
        # lower bounds above that (the same answer, without the exact search far from every zone)
        cutoff = need + self.margin
        now = self.keepout.clearances(q_ref, q_sub_ref if with_sub else None, cutoff=cutoff)
        then = self.keepout.clearances(q, q_sub if with_sub else None, cutoff=cutoff)
        approaching = {name: c - self.margin for name, c in then.items() if c < now[name] - 1e-12}
        if not approaching:
            return 1.0, None
        zone = min(approaching, key=approaching.get)
        room = max(approaching[zone], 0.0)
        if room >= need:
            return 1.0, None
        return float(np.sqrt(room / need)), zone  # the braking distance goes with the speed squared

    def check(self, q_ref, q_new, q_sub_ref=None, q_sub_new=None, dt: float | None = None,
              qdot_prev=None) -> KeepOutVerdict:
        q_ref, q_new = np.asarray(q_ref, dtype=float), np.asarray(q_new, dtype=float)
        with_sub = q_sub_ref is not None and q_sub_new is not None
        sub_ref = None if q_sub_ref is None else np.asarray(q_sub_ref, dtype=float)
        sub_new = None if q_sub_new is None else np.asarray(q_sub_new, dtype=float)
        if not self.keepout:
            return KeepOutVerdict(q_new, sub_new, 1.0, None, (), "")
        verdict = self._cut(q_ref, q_new, sub_ref, sub_new, with_sub)
        if dt is None or verdict.inside:
            return verdict
        f, zone = self.envelope(q_ref, verdict.q, dt, sub_ref if with_sub else None,
                                verdict.q_sub if with_sub else None)
        if f >= 1.0:
            return verdict
        f = max(f, self._gentlest(q_ref, verdict.q, dt, qdot_prev))
        if f >= 1.0:
            return verdict
        q = q_ref + f * (verdict.q - q_ref)
        q_sub = verdict.q_sub
        if with_sub:
            q_sub = sub_ref + f * (verdict.q_sub - sub_ref)
        if verdict.stopped:
            message = verdict.message + f"; slowed to {f:.0%} to brake in time"
            return KeepOutVerdict(q, q_sub, f * verdict.s, verdict.zone, verdict.inside, message)
        message = f"slowing for keep-out zone '{zone}' ({f:.0%} of the step: braking distance)"
        return KeepOutVerdict(q, q_sub, f, None, verdict.inside, message, slowed=zone)

    def _gentlest(self, q_ref, q, dt, qdot_prev) -> float:
        """The least share of the step that slows no joint from ``qdot_prev`` (the last command's velocity)
        faster than its acceleration limit: the envelope is kept with ``BRAKING_SHARE``'s headroom, so
        asking the joints for more would only be a command they cannot follow (0 without ``qdot_prev``)."""
        if qdot_prev is None:
            return 0.0
        v = (np.asarray(q, dtype=float) - q_ref) / dt
        prev = np.asarray(qdot_prev, dtype=float)
        a = np.asarray(self.robot.acceleration_limit, dtype=float) * dt
        lows = []
        for vi, pi, ai in zip(v, prev, a):
            if not np.isfinite(ai) or abs(vi) < 1e-15:
                continue
            # |f vi - pi| <= ai, the smallest f in [0, 1] on that interval
            lo, hi = sorted(((pi - ai) / vi, (pi + ai) / vi))
            if hi < 0.0 or lo > 1.0:
                continue  # no share meets it: the joint is already off its last speed, take the envelope's
            lows.append(max(lo, 0.0))
        return float(min(max(lows), 1.0)) if lows else 0.0

    def _cut(self, q_ref, q_new, sub_ref, sub_new, with_sub) -> KeepOutVerdict:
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
