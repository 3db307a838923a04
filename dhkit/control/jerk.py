"""Jerk-limited shaping: joint commands within the speed, acceleration AND jerk limits (ruckig, and a follower).

:class:`JerkShaper` is a :class:`~dhkit.control.compensation.LimitShaper` (the same ``track``, ``follow``,
``resync``, ``reset``, ``q``, ``wanted``, ``limited``) whose every tick goes on from the last command's state
(position, velocity, acceleration) within the limits:

- :meth:`~JerkShaper.track` (position mode, the winch), a target at rest (a step): the first ``dt`` of
  ruckig's time-optimal, jerk-limited trajectory (Berscheid and Kroeger 2021) to rest on it,
  phase-synchronised (every joint arrives together, on one straight line), so a step stops on its target:
  the v^2/2a overshoot of a command that stops at once is gone.
- :meth:`~JerkShaper.track`, a moving target (at sea): a critically damped third-order follower of the target's
  position, velocity and acceleration (fitted to the wanted stream), its jerk within the limit, braking in
  time for the speed and position limits. (ruckig re-planned every tick towards a target that moves every
  tick is bang-bang: its acceleration chatters at the jerk limit, which swung the hook at sea.)
- :meth:`~JerkShaper.follow` (velocity mode, and a hold: velocity zero): ruckig's velocity interface to the
  wanted velocity, braking in time for the position limits.

Each tick is one piece of a trajectory continuous in position, velocity and acceleration, with its jerk within
``JERK_SHARE`` of the limit, so the sampled command stream keeps the limits too: its speed
``(q_k - q_k-1) / dt``, that speed's change over a tick and the change of that change are averages of the
trajectory's speed, acceleration and jerk. What breaks the stream is a later stage's cut (keep-out) or a
reset: the shaper then goes on from what was really commanded.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from dhkit.control.compensation import ACCEL_SHARE, LimitShaper
from dhkit.errors import MissingDependencyError

JERK_SHARE = 0.9  # commands use at most this share of a joint's jerk limit (as ACCEL_SHARE for acceleration)
FIT_SAMPLES = 8  # the wanted stream's velocity and acceleration are fitted over this many ticks
SPEED_MARGIN = 0.99  # a moving target is followed at most at this share of the speed limit
TRACKING_TIME = 0.25  # [s] a moving target's error is closed with this time constant (at most: braking in time)


def _ruckig():
    try:
        import ruckig
    except ImportError:  # pragma: no cover - a dependency of dhkit, but say so clearly
        raise MissingDependencyError("jerk limits in a robot file need ruckig: pip install 'dhkit[jerk]'") from None
    return ruckig


@lru_cache(maxsize=16)
def _fit_weights(n: int, dt: float) -> np.ndarray:
    """``(3, n)``: the least-squares quadratic's (value, velocity, acceleration) at the newest of ``n`` samples."""
    t = (np.arange(n) - (n - 1)) * dt
    return np.linalg.pinv(np.stack([np.ones(n), t, 0.5 * t * t], axis=1))


def stop_distance(v: np.ndarray, a: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> np.ndarray:
    """An upper bound ``(k,)`` on how far a joint at speed ``v`` and acceleration ``a`` runs on before it stops
    (jerk ``jmax`` ramps the acceleration to ``-amax``, then it brakes), in the direction of ``v``."""
    s = np.sign(v)
    a_on = np.maximum(s * a, 0.0)  # acceleration that still speeds the joint up
    v_peak = np.abs(v) + a_on ** 2 / (2.0 * jmax)
    ramp = (a_on + amax) / jmax  # until the acceleration has turned to full braking
    return v_peak * ramp + v_peak ** 2 / (2.0 * amax)


def braking_speed(distance: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> np.ndarray:
    """The speed ``(k,)`` from which a joint stops within ``distance`` (from zero acceleration: the jerk ramps it
    to ``-amax``, then it brakes): ``d = v amax / jmax + v^2 / (2 amax)`` solved for ``v``."""
    lag = amax * amax / jmax
    return -lag + np.sqrt(lag * lag + 2.0 * amax * distance)


class JerkShaper(LimitShaper):
    """Joint commands ``(k,)`` within the position, velocity, acceleration AND jerk limits (ruckig).

    ``jerk`` ``(k,)`` [rad/s^3 or m/s^3] is finite on every joint (the robot file gives all or none);
    commands use ``share`` of the acceleration limit and ``jerk_share`` of the jerk limit. State beyond the
    :class:`LimitShaper`'s: the last command's acceleration ``a`` and the wanted stream's last velocity.
    """

    def __init__(self, lower, upper, velocity, acceleration, jerk, *, share: float = ACCEL_SHARE,
                 jerk_share: float = JERK_SHARE, tracking_time: float = TRACKING_TIME):
        super().__init__(lower, upper, velocity, acceleration, share=share)
        self.tracking_time = float(tracking_time)
        self.jmax = jerk_share * np.asarray(jerk, float)
        if not (np.all(np.isfinite(self.amax)) and np.all(np.isfinite(self.jmax)) and np.all(self.jmax > 0)):
            raise ValueError("a JerkShaper needs finite acceleration and jerk limits on every joint")
        rk = _ruckig()
        k = self.vmax.size
        self._rk = rk
        self._otg, self._dt = None, None
        self._inp, self._out = rk.InputParameter(k), rk.OutputParameter(k)
        self._inp.max_acceleration, self._inp.max_jerk = self.amax.tolist(), self.jmax.tolist()
        self.calculations = 0  # trajectories planned (a benchmark's count)

    def reset(self) -> None:
        super().reset()
        self.a = np.zeros_like(self.vmax)  # the last command's acceleration
        self._history: list[np.ndarray] = []  # the last wanted positions (track), oldest first
        self._fit_dt: float | None = None

    def resync(self, q, v) -> None:
        v_new = np.clip(np.asarray(v, dtype=float), -self.vmax, self.vmax)
        if self._dt:  # the speed change the cut made, as far as the joints can (their acceleration)
            self.a = np.clip((v_new - self.v) / self._dt, -self.amax, self.amax)
        super().resync(q, v_new)

    def _plan(self, dt: float):
        if self._otg is None or self._dt != dt:
            self._otg, self._dt = self._rk.Ruckig(self.vmax.size, dt), dt
        return self._otg, self._inp, self._out

    def _start(self, q_now) -> None:
        inp = self._inp
        inp.current_position = np.asarray(q_now, float).tolist()
        inp.current_velocity, inp.current_acceleration = self.v.tolist(), self.a.tolist()

    def track(self, q_now, wanted, dt: float, *, vmax=None) -> tuple[np.ndarray, np.ndarray]:
        """``(q, qdot)`` one tick on from ``q_now`` (where the last command put the joints) towards ``wanted``
        (where they should be at the end of this tick); ``vmax`` ``(k,)`` lowers the speed limit."""
        rk = self._rk
        q_now, wanted = np.asarray(q_now, float), np.clip(np.asarray(wanted, float), self.lower, self.upper)
        previous = self._wanted if self._wanted is not None and self._wanted.shape == wanted.shape else wanted
        vlim = self.vmax if vmax is None else np.minimum(self.vmax, np.abs(vmax))
        feed, accel = self._fit(wanted, dt)  # the wanted position's own velocity and acceleration
        feed = np.clip(feed, -vlim, vlim)
        # never arrive moving on at a position limit
        feed = np.where(((wanted >= self.upper) & (feed > 0)) | ((wanted <= self.lower) & (feed < 0)), 0.0, feed)
        # a target state the jerk can reach at all: not so fast that its acceleration carries it past vlim
        accel = np.clip(accel, -self.amax, self.amax)
        cap = np.sqrt(2.0 * self.jmax * np.maximum(vlim - np.abs(feed), 0.0))
        accel = np.where(accel * feed > 0, np.clip(accel, -cap, cap), accel)
        self._wanted = wanted
        otg, inp, out = self._plan(dt)
        moving = bool(np.any(np.abs(feed) > 1e-12) or np.any(np.abs(accel) > 1e-12))
        inp.synchronization = rk.Synchronization.No if moving else rk.Synchronization.Phase
        inp.max_velocity = vlim.tolist()
        inp.minimum_duration = None
        self._start(q_now)
        if moving:  # a moving target: followed by a linear law (ruckig's time-optimal plans chatter on it)
            return self._follow_moving(q_now, previous, wanted, feed, accel, dt, vlim)
        else:  # a step: time-optimal to rest on the target, every joint arriving together
            inp.control_interface = rk.ControlInterface.Position
            inp.target_position = wanted.tolist()
            inp.target_velocity = inp.target_acceleration = [0.0] * wanted.size
        result = otg.update(inp, out)
        self.calculations += 1
        return self._step(result, q_now, wanted, (wanted - q_now) / dt, dt, vlim)

    def _follow_moving(self, q_now, previous, wanted, feed, accel, dt, vlim):
        """One tick of constant jerk towards a moving target: the critically damped third-order law
        ``j = (p_t - p) / T^3 + 3 (v_t - v) / T^2 + 3 (a_t - a) / T`` (``T`` = ``TRACKING_TIME``), within the jerk
        limit, the acceleration limit and braking in time for the speed limit, integrated exactly over the tick
        (so the sampled stream keeps the limits). A time-optimal plan per tick (ruckig's) is bang-bang: on a
        target that moves every tick its acceleration chatters at the jerk limit and shakes the hook."""
        tau = self.tracking_time
        p, v, a = np.asarray(q_now, float), self.v, self.a
        vlim = SPEED_MARGIN * vlim  # the bounds below are one tick's: a little room for the next
        j = (previous - p) / tau ** 3 + 3.0 * (feed - v) / tau ** 2 + 3.0 * (accel - a) / tau
        j = np.clip(j, -self.jmax, self.jmax)
        # the acceleration after the tick within its limit and within what still brakes in time for vlim
        reach = v + a * dt  # the speed at the tick's end without jerk; braking is planned with half the jerk
        room_up = np.sqrt(self.jmax * np.maximum(vlim - reach, 0.0))
        room_down = np.sqrt(self.jmax * np.maximum(vlim + reach, 0.0))
        a_new = np.clip(a + j * dt, np.maximum(-self.amax, -room_down), np.minimum(self.amax, room_up))
        j = np.clip((a_new - a) / dt, -self.jmax, self.jmax)
        # and the speed within vlim at the tick's end (the speed's extreme within a tick of constant jerk is at
        # its end or where the acceleration crosses zero, and the braking bound keeps the latter within vlim)
        mean = v + 0.5 * a * dt  # and the tick's mean speed (the command's qdot)
        up = np.minimum(2.0 * (vlim - reach) / dt ** 2, 6.0 * (vlim - mean) / dt ** 2)
        down = np.maximum(-2.0 * (vlim + reach) / dt ** 2, -6.0 * (vlim + mean) / dt ** 2)
        j = np.clip(np.clip(j, down, up), -self.jmax, self.jmax)
        # a joint that could not stop before its position limit after this tick brakes with all its jerk now
        q = p + v * dt + 0.5 * a * dt * dt + j * dt ** 3 / 6.0
        v_new, a_new = v + a * dt + 0.5 * j * dt * dt, a + j * dt
        run_on = stop_distance(v_new, a_new, self.amax, self.jmax)
        late = ((v_new > 0) & (q + run_on >= self.upper)) | ((v_new < 0) & (q - run_on <= self.lower))
        j = np.where(late, np.clip(-np.sign(v_new) * self.jmax, (-self.amax - a) / dt, (self.amax - a) / dt), j)
        a_new = a + j * dt
        v_new = v + a * dt + 0.5 * j * dt * dt
        q = p + v * dt + 0.5 * a * dt * dt + j * dt ** 3 / 6.0
        self.q_from = np.array(p, dtype=float)
        clipped = (q < self.lower) | (q > self.upper)
        q = np.clip(q, self.lower, self.upper)
        qdot = (q - p) / dt
        self.v, self.a = np.where(clipped, 0.0, v_new), np.where(clipped, 0.0, a_new)
        at = 1.0 - 1e-9  # a bound reached: the jerk, acceleration or speed limit
        self.limited = bool(np.any(np.abs(j) >= self.jmax * at) or np.any(np.abs(a_new) >= self.amax * at)
                            or np.any(np.abs(qdot) >= vlim * at))
        self.q = q
        return q, qdot

    def _fit(self, wanted: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and acceleration ``(k,)`` of the wanted stream at its newest sample: a quadratic fitted by
        least squares to the last ``FIT_SAMPLES`` (Savitzky-Golay; differences would hand the joints the IK's
        answer-to-answer noise, divided by dt twice). A constant stream gives exactly zero."""
        history = self._history
        if history and (history[-1].shape != wanted.shape or self._fit_dt != dt):
            history.clear()
        self._fit_dt = dt
        history.append(wanted)
        while len(history) > FIT_SAMPLES:
            history.pop(0)
        n = len(history)
        if n < 3:
            if n < 2:
                return np.zeros_like(wanted), np.zeros_like(wanted)
            return (history[-1] - history[-2]) / dt, np.zeros_like(wanted)
        y = np.array(history) - history[-1]  # relative to the newest: a constant stream fits exactly zero
        weights = _fit_weights(n, dt)
        return weights[1] @ y, weights[2] @ y

    def follow(self, q_now, qdot, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(q, qdot)`` one tick on from ``q_now`` towards the wanted velocity ``qdot`` (zero: a brake), as near
        as the limits allow, braking in time for the position limits."""
        rk = self._rk
        self._wanted = None
        self._history.clear()
        q_now, qdot = np.asarray(q_now, float), np.clip(np.asarray(qdot, float), -self.vmax, self.vmax)
        # a joint that could not stop before its limit after this tick brakes now
        ahead = q_now + self.v * dt + 0.5 * self.a * dt * dt
        run_on = stop_distance(self.v, self.a, self.amax, self.jmax) + np.abs(self.v) * dt
        brake = ((self.v > 0) & (qdot >= 0) & (ahead + run_on >= self.upper)) | \
                ((self.v < 0) & (qdot <= 0) & (ahead - run_on <= self.lower))
        target = np.where(brake, 0.0, qdot)
        otg, inp, out = self._plan(dt)
        self._start(q_now)
        inp.control_interface = rk.ControlInterface.Velocity
        inp.synchronization = rk.Synchronization.No
        inp.target_velocity, inp.target_acceleration = target.tolist(), [0.0] * target.size
        inp.max_velocity = self.vmax.tolist()
        inp.minimum_duration = None
        result = otg.update(inp, out)
        self.calculations += 1
        q, qdot_out = self._step(result, q_now, None, qdot, dt, self.vmax)
        # a bound acted: the acceleration or speed limit, or braking for a position limit (a velocity reached over
        # a few ticks is not one: under a jerk limit no velocity changes at once)
        at = 1.0 - 1e-6
        self.limited = bool(np.any(np.abs(self.a) >= self.amax * at) or np.any(np.abs(self.v) >= self.vmax * at)
                            or np.any(brake & (qdot != 0)))
        return q, qdot_out

    def _step(self, result, q_now, wanted, wanted_v, dt, vlim):
        otg, inp, out = self._otg, self._inp, self._out
        if result not in (self._rk.Result.Working, self._rk.Result.Finished):  # never expected: stop safely
            inp.control_interface = self._rk.ControlInterface.Velocity
            inp.target_velocity = [0.0] * vlim.size
            inp.target_acceleration = [0.0] * vlim.size
            inp.minimum_duration = None
            otg.update(inp, out)
        self.q_from = np.array(q_now, dtype=float)
        q = np.clip(np.asarray(out.new_position, float), self.lower, self.upper)
        qdot = (q - q_now) / dt
        v_new, a_new = np.asarray(out.new_velocity, float), np.asarray(out.new_acceleration, float)
        clipped = (q != np.asarray(out.new_position))
        self.v, self.a = np.where(clipped, 0.0, v_new), np.where(clipped, 0.0, a_new)
        if wanted is not None:
            self.limited = bool(np.any(np.abs(q - wanted) > (1e-9 + 1e-6 * vlim) * dt))
        else:
            self.limited = bool(np.any(np.abs(qdot - wanted_v) > 1e-9 + 1e-6 * vlim))
        self.q = q
        return q, qdot


def continue_from(shaper: LimitShaper, q_last, dt: float) -> None:
    """Go on from the last command ``q_last`` ``(k,)``: where a later stage (keep-out) changed what the shaper
    commanded, from what was really commanded (at the speed of that step), rather than from rest."""
    q_last = np.asarray(q_last, dtype=float)
    if shaper.q is None or shaper.q.shape != q_last.shape or np.allclose(shaper.q, q_last, rtol=0.0, atol=1e-12):
        return
    if shaper.q_from is not None and shaper.q_from.shape == q_last.shape:
        shaper.resync(q_last, (q_last - shaper.q_from) / dt)
    else:
        shaper.reset()


def brake(shaper: LimitShaper, q_last, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(q, qdot)``: a hold, one tick of braking to rest from the last command ``q_last`` within the limits."""
    continue_from(shaper, q_last, dt)
    return shaper.follow(q_last, np.zeros(np.shape(q_last)), dt)


def jerk_shaper(chain, joints: slice = slice(None)) -> JerkShaper | None:
    """A :class:`JerkShaper` of ``chain``'s ``joints`` (a robot, a sub-chain), None without jerk limits."""
    if chain is None or not chain.jerk_limited:
        return None
    return JerkShaper(chain.lower[joints], chain.upper[joints], chain.velocity_limit[joints],
                      chain.acceleration_limit[joints], chain.jerk_limit[joints])


def jerk_shapers(robot) -> tuple[JerkShaper | None, JerkShaper | None]:
    """``(arm, sub)``: the jerk shapers of ``robot``'s arm and sub-chain, ``(None, None)`` without jerk limits."""
    return jerk_shaper(robot), jerk_shaper(robot.end_effector)


__all__ = ["JERK_SHARE", "JerkShaper", "brake", "braking_speed", "continue_from", "jerk_shaper", "jerk_shapers",
           "stop_distance"]
