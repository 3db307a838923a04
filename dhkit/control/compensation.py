"""Motion compensation at sea: earth-fixed targets in the moving base frame, and heave compensation.

Frames. The *vessel* frame moves with the hull (pose from the MRU, :class:`~dhkit.sea.vessel.VesselState`);
the robot's frame is the ``<mount>`` placement ``M`` in it. The *earth* command frame is where the
robot's frame would be with the vessel at rest, so on a calm sea both modes command the same points.
An earth-frame point ``x`` (robot-frame coordinates of the calm sea) is, in the moving robot frame::

    x_base = (T_v M)^-1 M x,     T_v = [Rz(yaw) Ry(pitch) Rx(roll) | surge, sway, heave]

In velocity mode the base's own motion is added as feed-forward: ``d x_base / dt`` of that point.
Active heave compensation pays the rope out and in by how much the tip's earth height differs from
where the same joints would put it on a calm sea, so the hook holds its earth-fixed height while the
operator's winch axis moves the set point.

What is commanded is what the joints can do: at sea every arm and winch command is shaped by a
:class:`LimitShaper` within the joints' speed AND acceleration limits (``acceleration`` in the robot
file), so the winch, shaped the same way, can take up the vertical motion the boom cannot follow,
against where the arm will really be.

What the vessel does is estimated from the MRU stream (:class:`~dhkit.control.estimator.WaveEstimator`,
``estimator=None`` for the latest pose as received): each pose is taken as true at its receipt less its
``latency`` and at the MRU's ``lever`` arm, and predicted to the instant a command is for.

Never beyond what it knows: the pose is predicted ahead by at most one tick plus the message's age,
and a pose older than ``stale_after`` (250 ms) stops compensation (the crane then simply rides with
the vessel); :attr:`Compensator.status` says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhkit.control.authority import Authority
from dhkit.control.estimator import WaveEstimator
from dhkit.errors import InvalidParameterError
from dhkit.model.dh import pose as placement

MODES = ("off", "tip", "tip+winch")
FRAMES = ("earth", "vessel")
STALE_AFTER = 0.25  # [s] an MRU silent this long is no longer trusted
SATURATION = 0.999  # a joint at this share of its speed limit counts as saturated
ACCEL_SHARE = 0.9  # commands use at most this share of a joint's acceleration limit: the rest is the servo's
#                    margin to stay on them (see tests/test_sim_plant.py: at the full limit it falls behind)
CATCH_UP = 0.5  # share of that acceleration a joint plans to spend closing a position error, the rest is left
#                 for following the target's own acceleration (braking curve v = sqrt(2 CATCH_UP a |e|))


_EPS = 1e-3  # [s] the derivative of an exact pose prediction, so a difference is exact enough


def _split(v: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(horizontal, vertical)`` parts of a robot-frame vector, ``up`` the earth vertical (unit, robot frame)."""
    vertical = float(v @ up) * up
    return v - vertical, vertical


class LimitShaper:
    """Joint commands ``(k,)`` within the position, velocity AND acceleration limits, so that what is
    commanded is what the joints can do.

    :meth:`track` follows a wanted position (position mode, the winch): feed-forward of the wanted
    position's own velocity plus a correction of the error that brakes in time (``sqrt(2 c a |e|)``,
    never more than closing it in one tick); :meth:`follow` takes a wanted velocity (velocity mode).
    Both then keep the speed within the limit, brake in time for the position limits, change the speed
    by at most ``ACCEL_SHARE * acceleration * dt`` per tick and clamp to the position limits. Joints
    without an acceleration limit (``inf``) are limited by speed only. ``limited`` after a call: a
    bound (speed, acceleration, braking) changed what was wanted.
    """

    def __init__(self, lower, upper, velocity, acceleration, *, share: float = ACCEL_SHARE,
                 catch_up: float = CATCH_UP):
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.vmax = np.asarray(velocity, float)
        self.amax = share * np.asarray(acceleration, float)
        self.catch_up = float(catch_up)
        self.reset()

    def reset(self) -> None:
        self.v = np.zeros_like(self.vmax)  # the last command's velocity
        self.q: np.ndarray | None = None  # the last command's position
        self.q_from: np.ndarray | None = None  # where the last command started (its tick's q_now)
        self._wanted: np.ndarray | None = None  # the last wanted position (track)
        self.limited = False

    @property
    def wanted(self) -> np.ndarray | None:
        """The last wanted position (:meth:`track`), None after :meth:`follow` or a reset."""
        return None if self._wanted is None else self._wanted.copy()

    def track(self, q_now, wanted, dt: float, *, vmax=None) -> tuple[np.ndarray, np.ndarray]:
        """``(q, qdot)`` one tick on from ``q_now`` (where the last command put the joints) towards ``wanted``
        (where they should be at the end of this tick); ``vmax`` ``(k,)`` lowers the speed limit."""
        q_now, wanted = np.asarray(q_now, float), np.clip(np.asarray(wanted, float), self.lower, self.upper)
        previous = self._wanted if self._wanted is not None and self._wanted.shape == wanted.shape else wanted
        vlim = self.vmax if vmax is None else np.minimum(self.vmax, np.abs(vmax))
        feed = np.clip((wanted - previous) / dt, -vlim, vlim)  # the wanted position's own velocity
        e = previous - q_now  # the error now (the wanted position for now, less where the joints are)
        with np.errstate(invalid="ignore"):  # no acceleration limit: no braking bound (inf * 0 is not one)
            braking = np.where(np.isfinite(self.amax), np.sqrt(2.0 * self.catch_up * self.amax * np.abs(e)), np.inf)
        correction = np.sign(e) * np.minimum(np.abs(e) / dt, braking)
        self._wanted = wanted
        deadbeat = (wanted - q_now) / dt
        return self._limit(q_now, feed + correction, deadbeat, dt, vlim)

    def follow(self, q_now, qdot, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(q, qdot)`` one tick on from ``q_now`` at the wanted velocity ``qdot``, as near as the limits allow."""
        self._wanted = None
        qdot = np.asarray(qdot, float)
        return self._limit(np.asarray(q_now, float), qdot, qdot, dt, self.vmax)

    def resync(self, q, v) -> None:
        """A later stage (keep-out) changed the last command: go on from what was really commanded, position
        ``q`` and velocity ``v``, rather than from rest (a sudden stop the joints could not make)."""
        self.q = np.array(q, dtype=float)
        self.v = np.clip(np.asarray(v, dtype=float), -self.vmax, self.vmax)

    def _limit(self, q_now, v, wanted_v, dt, vlim):
        self.q_from = np.array(q_now, dtype=float)
        v = np.clip(v, -vlim, vlim)
        a = self.amax
        finite = np.isfinite(a)
        # brake in time for the position limits: after this tick the joint must still stop before the limit
        with np.errstate(invalid="ignore", over="ignore"):
            room_up, room_down = np.maximum(self.upper - q_now, 0.0), np.maximum(q_now - self.lower, 0.0)
            stop_up = -a * dt + np.sqrt((a * dt) ** 2 + 2.0 * a * room_up)
            stop_down = -a * dt + np.sqrt((a * dt) ** 2 + 2.0 * a * room_down)
        v = np.where(finite, np.clip(v, -np.where(finite, stop_down, np.inf), np.where(finite, stop_up, np.inf)), v)
        step = np.where(finite, a * dt, np.inf)
        v = np.clip(v, self.v - step, self.v + step)
        q = np.clip(q_now + v * dt, self.lower, self.upper)
        qdot = (q - q_now) / dt
        self.limited = bool(np.any(np.abs(qdot - wanted_v) > 1e-9 + 1e-6 * vlim))
        self.v, self.q = qdot, q
        return q, qdot


@dataclass(frozen=True)
class CompensationStatus:
    """``state``: ``off`` (vessel frame or mode off), ``waiting`` (no MRU yet), ``active`` or ``stale``;
    ``age`` [s] of the last vessel pose (None before the first); ``message`` a sentence for the operator."""

    state: str
    age: float | None
    message: str


class Compensator:
    """Maps earth-frame targets into the base frame from the latest vessel pose; drives heave compensation.

    ``mode``: ``off``, ``tip`` (the tip holds earth-fixed targets) or ``tip+winch`` (the winch also holds
    the hook's earth height). ``frame``: ``earth`` (the operator commands earth-fixed points) or ``vessel``
    (no compensation: the operator commands in the moving base frame).
    """

    def __init__(self, robot, mode: str = "tip+winch", frame: str = "earth", *, stale_after: float = STALE_AFTER,
                 estimator="wave"):
        if mode not in MODES:
            raise InvalidParameterError(f"compensation '{mode}' is not one of {', '.join(MODES)}")
        if frame not in FRAMES:
            raise InvalidParameterError(f"frame '{frame}' is not one of {', '.join(FRAMES)}")
        if not (np.isfinite(stale_after) and stale_after > 0):
            raise InvalidParameterError(f"stale_after must be > 0 s, got {stale_after}")
        self.robot = robot
        # what the vessel state is: "wave" a WaveEstimator on the MRU stream, None the latest pose extrapolated
        self.estimator = WaveEstimator() if estimator == "wave" else estimator
        self.mode, self.frame, self.stale_after = mode, frame, float(stale_after)
        self.mount = robot.mount.placement if robot.mount is not None else np.eye(4)
        self._mount_inv = np.linalg.inv(self.mount)
        self.arm_shaper = LimitShaper(robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit)
        sub = robot.end_effector
        self.winch_shaper = None if sub is None else LimitShaper(
            sub.lower[:1], sub.upper[:1], sub.velocity_limit[:1], sub.acceleration_limit[:1])
        # how much of the motion to take out, per axis, so that the joints can follow (dhkit.control.authority)
        self.authority = Authority(self.arm_shaper.vmax, self.arm_shaper.amax, None if sub is None else (
            float(self.winch_shaper.vmax[0]), float(self.winch_shaper.amax[0])), weights=robot.upper - robot.lower,
            priority="horizontal" if mode == "tip+winch" and sub is not None else "vertical")
        self.reset()

    def reset(self) -> None:
        """Forget everything: the vessel pose stream and what the ticks left (:meth:`reset_control`)."""
        self._pose: np.ndarray | None = None
        self._velocity = np.zeros(6)
        self._received: float | None = None  # controller time the last pose arrived
        self._valid: float | None = None  # controller time the last pose was true (received less its latency)
        self._lever = np.zeros(3)  # [m] the vessel-frame point the MRU's translations are of
        if self.estimator is not None:
            self.estimator.reset()
        self.reset_control()

    def reset_control(self) -> None:
        """Forget what the controller's ticks left (the earth goal, the gains, the shapers, the counters, the
        winch offset); the vessel pose stream (an input, not a tick's) stays."""
        self._goal: np.ndarray | None = None  # the operator's earth-frame tip goal (earth coordinates)
        self._target: np.ndarray | None = None  # the last compensated robot-frame target (target())
        self._x_op: np.ndarray | None = None  # its point held on the vessel (what off commands)
        self.winch_offset = 0.0  # [m] rope added by compensation on the last tick (the controller's commit books it)
        self.ticks = 0
        self.saturated_ticks = 0
        self.stale_ticks = 0
        self._limited = False  # a shaper's bound changed this tick's command
        self._last_qdot: np.ndarray | None = None  # the last counted command's arm velocity
        self.arm_shaper.reset()
        self.authority.reset()
        if self.winch_shaper is not None:
            self.winch_shaper.reset()

    @property
    def enabled(self) -> bool:
        return self.mode != "off" and self.frame == "earth"

    # ---- the MRU side -------------------------------------------------------------------------
    def update(self, vessel, now: float) -> None:
        """A new vessel pose (``VesselState``-like: ``pose`` (6,), ``velocity`` (6,)) received at ``now`` [s]."""
        pose = np.asarray(vessel.pose, dtype=float)
        vel = np.asarray(vessel.velocity, dtype=float)
        if pose.shape != (6,) or vel.shape != (6,) or not (np.all(np.isfinite(pose)) and np.all(np.isfinite(vel))):
            raise InvalidParameterError("a vessel pose is 6 finite values and 6 finite velocities")
        self._pose, self._velocity, self._received = pose, vel, float(now)
        self._valid = float(now) - max(0.0, float(getattr(vessel, "latency", 0.0) or 0.0))
        lever = getattr(vessel, "lever", None)
        self._lever = np.zeros(3) if lever is None else np.asarray(lever, dtype=float)
        if self.estimator is not None:
            self.estimator.update(self._valid, pose)

    def vessel_pose(self, t: float) -> np.ndarray:
        """The vessel's centre-of-motion pose ``(6,)`` at controller time ``t`` [s]: the estimator's prediction
        (or, before it is ready, the latest pose moved on at its velocity), the MRU's lever arm taken off."""
        if self.estimator is not None and self.estimator.ready:
            p = self.estimator.predict(t)[0]
        else:
            p = self._pose + self._velocity * (float(t) - self._valid)
        return self._centre(p)

    def _centre(self, p: np.ndarray) -> np.ndarray:
        if not self._lever.any():
            return p
        out = np.array(p, dtype=float)
        out[:3] -= placement(np.zeros(3), p[3:])[:3, :3] @ self._lever
        return out

    def status(self, now: float) -> CompensationStatus:
        if not self.enabled:
            return CompensationStatus("off", self._age(now), f"compensation off ({self.frame} frame)")
        if self._received is None:
            return CompensationStatus("waiting", None, "no vessel pose from the MRU yet: not compensating")
        age = self._age(now)
        if age > self.stale_after:
            return CompensationStatus("stale", age, f"MRU stale ({age * 1000:.0f} ms without a vessel pose): "
                                                    "compensation stopped, riding with the vessel")
        return CompensationStatus("active", age, f"compensating ({self.mode})")

    def _age(self, now: float) -> float | None:
        return None if self._received is None else max(0.0, float(now) - self._received)

    def active(self, now: float) -> bool:
        return self.status(now).state == "active"

    def _base_in_earth(self, now: float, lead: float) -> np.ndarray:
        """``T_v M`` ``(4, 4)`` predicted ``lead`` [s] past ``now`` (at most one tick past the last pose's age)."""
        p = self.vessel_pose(float(now) + lead)
        return placement(p[:3], p[3:]) @ self.mount

    # ---- the controller side ------------------------------------------------------------------
    def target(self, x_earth: np.ndarray, now: float, lead: float) -> np.ndarray:
        """The robot-frame point ``(3,)`` that is earth-fixed point ``x_earth`` ``lead`` [s] from now."""
        if not self.active(now):
            self._goal = self._target = self._x_op = None
            return self._frozen_target(x_earth)
        base = self._base_in_earth(now, lead)
        world = self.mount @ np.append(x_earth, 1.0)
        self._goal = world[:3]
        full = np.linalg.solve(base, world)[:3]  # the point held earth-fixed: full compensation
        ahead = np.linalg.solve(self._base_in_earth(now, lead + _EPS), world)[:3]
        x_op = np.asarray(x_earth, dtype=float)  # the point held on the vessel: no compensation
        up = base[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # the earth vertical in the robot frame
        delta, rate = _split(full - x_op, up), _split((ahead - full) / _EPS, up)
        tip, jac = self._jacobian(both=True)  # the guard: how far the last command fell short of its target
        error = None if self._target is None or self.arm_shaper.q is None else _split(self._target - tip, up)
        k_h, k_v = self.authority.arm(jac, delta, rate, now, error)
        self._target, self._x_op = x_op + k_h * delta[0] + k_v * delta[1], x_op
        return self._target

    def _jacobian(self, both: bool = False):
        """The arm's position Jacobian ``(3, n)`` at the last command (home before the first); ``both``:
        ``(tip, jacobian)``."""
        q = self.arm_shaper.q if self.arm_shaper.q is not None else self.robot.home
        p, jac = self.robot.position_jacobian_batch(np.asarray(q, float)[None])
        return (p[0], jac[0]) if both else jac[0]

    def _frozen_target(self, x_earth: np.ndarray) -> np.ndarray:
        # stale or waiting: the last known pose, held still (never extrapolated), or the calm sea
        if self._pose is None or not self.enabled:
            return np.asarray(x_earth, dtype=float)
        p = self._centre(self._pose)
        base = placement(p[:3], p[3:]) @ self.mount
        return np.linalg.solve(base, self.mount @ np.append(x_earth, 1.0))[:3]

    def velocity(self, xdot_earth: np.ndarray, x_base: np.ndarray, now: float, lead: float) -> np.ndarray:
        """Robot-frame velocity ``(3,)``: the operator's earth-frame ``xdot_earth`` turned into the base,
        plus the feed-forward that keeps point ``x_base`` earth-fixed against the base's motion."""
        if not self.active(now):
            self._goal = None
            return np.asarray(xdot_earth, dtype=float)
        eps = _EPS
        b0, b1 = self._base_in_earth(now, lead), self._base_in_earth(now, lead + eps)
        world = b0 @ np.append(x_base, 1.0)
        feed = (np.linalg.solve(b1, world)[:3] - x_base) / eps
        # with the authority's gains (vertical, horizontal) so that the joints can follow
        up = b0[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        parts = _split(feed, up)
        zero = (np.zeros(3), np.zeros(3))
        k_h, k_v = self.authority.arm(self._jacobian(), zero, parts, now)
        feed = k_h * parts[0] + k_v * parts[1]
        turn = b0[:3, :3].T @ self.mount[:3, :3]  # earth command axes -> robot axes
        if self._goal is None:
            self._goal = world[:3]
        self._goal = self._goal + self.mount[:3, :3] @ np.asarray(xdot_earth, dtype=float) * lead
        return turn @ np.asarray(xdot_earth, dtype=float) + feed

    def winch(self, rope_operator: float, q_arm: np.ndarray, now: float, lead: float) -> float:
        """The rope length [m] that holds the hook at the earth height ``goal_z - rope_operator``: the
        operator's earth tip goal less the operator's rope, for the commanded arm joints ``q_arm``.
        Outside ``tip+winch`` (or before a goal is known) the operator's own length."""
        if self.mode != "tip+winch" or not self.active(now) or self._goal is None:
            return float(rope_operator)
        tip = np.append(self.robot.fk_batch(np.asarray(q_arm, float)[None])[0], 1.0)
        base = self._base_in_earth(now, lead)
        at_sea = base @ tip
        offset = float(at_sea[2] - self._goal[2])
        shaper = self.winch_shaper
        error = None if shaper.q is None or shaper.wanted is None else float(shaper.wanted[0] - shaper.q[0])
        rope = float(rope_operator) + self.authority.winch(offset, now, error) * offset
        if self._x_op is not None:  # the swing check: the hook as commanded against as without compensation
            self.authority.hook(at_sea[:3], rope, (base @ np.append(self._x_op, 1.0))[:3], float(rope_operator), now)
        return rope

    # ---- shaping: what is commanded is what the joints can do ---------------------------------------
    def shape_arm(self, q, qdot, q_last, theta_a, mode: str, dt: float, *, wanted=None, speed_limit=None,
                  fresh: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(q, qdot)`` ``(n,)``: the arm's command of one tick (``q``, ``qdot``) within the joints' speed and
        acceleration limits. In position mode ``wanted`` ``(n,)`` is the joints to reach (default ``q``) and
        ``speed_limit`` ``(n,)`` [rad/s] the speed allowed for it (default the joints' limits).

        Position mode tracks ``wanted`` from ``q_last`` (the last command); velocity mode takes ``qdot`` from
        the measured ``theta_a``. ``fresh`` false (a hold came between): start again from rest, which is what
        was last commanded; a later stage (keep-out) that changed the last command: go on from what it
        commanded."""
        shaper = self.arm_shaper
        if not fresh or (mode == "position" and shaper.q is None):
            shaper.reset()
        elif mode == "position" and not np.allclose(shaper.q, q_last, atol=1e-12):
            if shaper.q_from is not None and shaper.q_from.shape == np.shape(q_last):
                shaper.resync(q_last, (np.asarray(q_last, dtype=float) - shaper.q_from) / dt)  # the keep-out stage
            else:
                shaper.reset()
        if mode == "position":
            q, qdot = shaper.track(q_last, q if wanted is None else wanted, dt, vmax=speed_limit)
        else:
            q, qdot = shaper.follow(theta_a, qdot, dt)
        self._limited = shaper.limited
        return q, qdot

    def shape_winch(self, rope_now: float, wanted: float, dt: float, *, fresh: bool = True) -> tuple[float, float]:
        """``(rope, rate)``: the winch towards the ``wanted`` rope length within its speed and acceleration
        limits, from ``rope_now`` (the last command, or in velocity mode the measured length)."""
        shaper = self.winch_shaper
        if not fresh:
            shaper.reset()
        q, qdot = shaper.track([rope_now], [wanted], dt)
        self._limited |= shaper.limited
        return float(q[0]), float(qdot[0])

    def count(self, command, limit: np.ndarray, sub_limit: np.ndarray | None, now: float,
              acceleration: np.ndarray | None = None) -> None:
        """Book-keeping of one emitted command: ticks, saturated ticks (a joint at its speed limit, a shaper's
        bound changed what was wanted, or a speed change faster than the ``acceleration`` limit ``(n,)``)
        and stale ticks."""
        self.ticks += 1
        sat, self._limited = self._limited, False
        sat |= bool(np.any(np.abs(command.qdot) >= SATURATION * limit))
        if sub_limit is not None and command.qdot_sub is not None:
            sat |= bool(np.any(np.abs(command.qdot_sub) >= SATURATION * sub_limit))
        previous = self._last_qdot
        if acceleration is not None and previous is not None and previous.shape == command.qdot.shape:
            sat |= bool(np.any(np.abs(command.qdot - previous) > acceleration * command.dt))
        self._last_qdot = np.array(command.qdot, dtype=float)
        self.saturated_ticks += int(sat)
        self.stale_ticks += int(self.status(now).state == "stale")

    @property
    def saturation(self) -> float:
        """Share of ticks [0, 1] on which a limit (speed, acceleration, braking) bound the command."""
        return self.saturated_ticks / self.ticks if self.ticks else 0.0
