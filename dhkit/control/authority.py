"""Compensation authority: how much of the vessel's motion the arm and the winch take out, per axis.

Full compensation asks the joints for whatever the sea asks of them. When that is more than their speed
or acceleration limits allow, commanding it anyway saturates the shaper: the joints fall behind the
wave, the tip moves out of phase with it (further than with no compensation at all) and swings the
hook. So compensation is scaled instead: the tip's target is ``x_op + k_h d_h + k_v d_v``, where
``x_op`` is the operator's point held on the vessel (what "off" commands), ``d_v`` the earth-vertical
part of the displacement that would hold it earth-fixed and ``d_h`` the horizontal rest, and the
winch pays out ``k_w`` of the hook's remaining height error. With gains ``0 <= k <= 1`` that the
joints can follow, the earth-frame motion left is ``(1 - k)`` times the uncompensated one: never more.

The gains come from a feasibility check over the wave band. Each tick the joint speeds that full
compensation of each part would need (``J^+ d_dot``, at the last command) and their rates of change
(accelerations) are divided by the joints' limits; the envelope is ``CREST`` (sqrt 2: a sine's peak) times
their rms over an exponential window of ``RELEASE`` seconds (a few wave periods), so a gain is set for
the waves of the last half minute, not the current sample, and not for its single largest wave. (A
peak-hold envelope, judged at 60 % of the limits, cut what the joints could follow: in the docs' headline
case, Hs 2.5 m / Tp 9 s, heading 150 deg, seed 101, it took hook z from 99.3 % without the authority to
67 %, the arm's vertical gain to 0 for half a minute, and the winch, taking up what the arm gave up, to
0.4; the joints saturate a few per cent of the time on the wave crests and still follow, and the guard
and the swing check catch what they do not. With the rms envelope, 120 s runs on seed 101: hook z 99.4 %
there, 45 % in the issue's beam seas, heading 90 deg (peak-hold 29 %, no authority 16 % with a limit
violation), 55 % at Hs 4 m / Tp 11 s (peak-hold 37 %, no authority 48 % and a swing above off's).)
One axis comes first (``priority``): its gain is the largest whose envelope stays within ``SHARE`` of
every joint's speed and acceleration limit, the other gets what is left of each joint. Vertical first for
``tip`` compensation; with ``tip+winch`` the winch serves the heave, so the arm serves horizontal first
(the tip's horizontal motion is what swings the hook) and the winch takes up the height the arm gives up.
The winch's gain is found the same way from the rope's own speed and acceleration (``WINCH_SHARE``: 0.95
let the beam seas' swing grow above off's on tune seeds). A gain falls as fast as the envelope says, but
its own change (``k_dot d``) is kept within ``RATE_SHARE`` of the joints' (and the winch's) speeds, and
it recovers slowly (``RECOVER`` per second).
The feasibility check is a prediction; a guard checks it against what the joints really do. Each tick
the last command's tracking error per axis (the target less where the commanded joints put the tip;
for the winch the wanted rope less the commanded one) is compared with the compensation that was
asked for (``k d``): the remaining motion is ``(1 - k) d + e``, no more than the uncompensated ``d``
while ``|e| <= k |d|``. Over each block of ``GUARD_WINDOW`` seconds (from ``GUARD_START``, past the
gains' own start) the error's rms must stay within ``GUARD`` (a half) of the compensation's, else that
axis's cap is halved (``CUT``); a block within it raises the cap by ``GUARD_RISE``; each gain is at most
its cap (and moves towards it as slowly as the feasibility gains do). So compensation the joints do
not follow is given up, whatever the check predicted (a joint limit, the IK's own answer, a posture).
The hook's swing is judged the same way, by a model: two shadow pendulums (small angles, the rope's
length and the pivot's acceleration as commanded: ``theta'' = -((g + z'') theta + a_xy) / L - 2 (L'/L)
theta'``) hang one from the compensated tip on the compensated rope and one from the point held on
the vessel on the operator's rope (what ``off`` does). While the compensated one's rms swing over
``SWING_WINDOW`` exceeds ``SWING_SHARE`` of the other's, the caps of all three gains fall together at
``SWING_CUT`` per second (a saturated arm's jerks near the pendulum's own period and a winch paying out
against a swinging hook both pump it up), and rise again at ``RECOVER``.
Nothing integrates: the reference is the operator's point plus a share of an exact displacement, so it
never winds up or drifts from the operator's target, whatever the shaper had to cut.

Constants chosen on seeds 0-19 of the benchmark's sea states (benchmarks/sea.py), not on its report seeds
(101, 202, 303); the guard's and the swing check's (``GUARD*``, ``CUT``, ``SWING_*``) from the reasoning
above, checked on seed 0 (Hs 4 m, beam seas) and the tests, not tuned further.
"""

from __future__ import annotations

import math

import numpy as np

SHARE = 0.6  # the envelope of the compensation's demand stays within this share of each speed/acceleration limit
WINCH_SHARE = 0.6  # the same for the rope's speed and acceleration
CREST = 1.41  # the envelope is this many times the demand's rms (a sine's peak: sqrt 2)
RELEASE = 30.0  # [s] the time constant of the demand's mean square (several wave periods)
RECOVER = 0.05  # [1/s] the fastest a gain rises again (0 to 1 in 20 s)
RATE_SHARE = 0.1  # a gain's own change moves the joints by at most this share of their speed limits
SMOOTHING = 0.2  # [s] low-pass of the rope rate estimate (the wave band is below 0.5 Hz)
GUARD = 0.5  # the tracking error's spread stays within this share of the compensation's, else the cap falls
GUARD_WINDOW = 10.0  # [s] the guard judges blocks of this length (about a wave period)
GUARD_FLOOR = 0.02  # [m] a tracking error below this (rms) is never the compensation's fault
GUARD_START = 20.0  # [s] the first block starts this long after the first tick (the gains' start transient)
CUT = 0.5  # a block the joints did not follow halves the cap; a block they did raises it by GUARD_RISE
GUARD_RISE = 0.25
SWING_WINDOW = 30.0  # [s] the shadow pendulums' rms swing is over about this long
SWING_SHARE = 0.9  # the compensated shadow swings at most this share of the uncompensated one
SWING_CUT = 0.1  # [1/s] the fastest the swing check lowers a cap
SWING_START = 20.0  # [s] the swing check judges from this long after the first tick
SWING_DAMPING = 0.02  # the shadows' damping ratio (a hook in air: a little)
GRAVITY = 9.81  # [m/s^2]
DAMPING = 1e-3  # [m] the pseudo-inverse's damping (near singular postures: no huge joint speeds)


def _pinv(jac: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Damped least-squares inverse ``(n, 3)`` of a position Jacobian ``(3, n)`` with joint ``weights`` ``(n,)``
    (the joints' ranges, as the dls solver scales its columns: a redundant arm moves as the IK moves it)."""
    jw = jac * weights
    return weights[:, None] * (jw.T @ np.linalg.inv(jw @ jw.T + DAMPING**2 * np.eye(jac.shape[0])))


class _Envelope:
    """``CREST`` times the rms of demand shares ``(k,)`` over an exponential window of time constant ``RELEASE``
    (weighted from the first sample on, so the start is not read as a calm sea)."""

    def __init__(self, size: int):
        self.square = np.zeros(size)
        self.weight = 0.0

    def update(self, share: np.ndarray, elapsed: float) -> np.ndarray:
        self.weight = self.weight * math.exp(-elapsed / RELEASE) + elapsed
        a = elapsed / self.weight
        self.square = (1 - a) * self.square + a * np.square(np.nan_to_num(share))
        return CREST * np.sqrt(self.square)


class _Block:
    """Mean squares of a vector over the current block of the guard (``GUARD_WINDOW`` seconds)."""

    def __init__(self):
        self.error = self.wanted = self.time = 0.0

    def add(self, error, wanted, elapsed: float) -> None:
        e, w = np.atleast_1d(np.asarray(error, float)), np.atleast_1d(np.asarray(wanted, float))
        self.error += float(e @ e) * elapsed
        self.wanted += float(w @ w) * elapsed
        self.time += elapsed


class _Pendulum:
    """A shadow hook: the rope's small angles ``(2,)`` from the earth vertical below a moving pivot (earth
    frame) on a rope of varying length; :meth:`step` returns the rms swing [rad] over ``SWING_WINDOW``."""

    def __init__(self):
        self.theta, self.rate = np.zeros(2), np.zeros(2)
        self._last: tuple | None = None  # (t, pivot, velocity, rope)
        self.square = self.weight = 0.0

    def step(self, pivot, rope: float, now: float) -> float:
        pivot, rope = np.asarray(pivot, float), max(float(rope), 0.5)
        last = self._last
        if last is None or now <= last[0]:
            self._last = (float(now), pivot, None, rope)
            return math.sqrt(self.square)
        h = float(now) - last[0]
        vel = (pivot - last[1]) / h
        acc = np.zeros(3) if last[2] is None else (vel - last[2]) / h
        rope_rate = (rope - last[3]) / h
        self._last = (float(now), pivot, vel, rope)
        steps = max(1, int(math.ceil(h / 0.01)))
        for i in range(steps):  # semi-implicit Euler, the rope's length interpolated across the tick
            length = last[3] + (rope - last[3]) * (i + 0.5) / steps
            w2 = max(GRAVITY + acc[2], 0.1) / length
            self.rate = self.rate + h / steps * (-w2 * self.theta - acc[:2] / length
                                                 - (2 * rope_rate / length + 2 * SWING_DAMPING * math.sqrt(w2))
                                                 * self.rate)
            self.theta = np.clip(self.theta + h / steps * self.rate, -1.5, 1.5)
        decay = math.exp(-h / SWING_WINDOW)
        self.weight = self.weight * decay + h
        a = h / self.weight
        self.square = (1 - a) * self.square + a * float(self.theta @ self.theta)
        return math.sqrt(self.square)


class Authority:
    """The gains ``k_h``, ``k_v`` (arm) and ``k_w`` (winch) in [0, 1]; see the module's docstring.

    ``vmax``/``amax`` ``(n,)``: the arm's speed and acceleration limits as the shaper uses them; ``winch``
    ``(vmax, amax)`` of the rope, or None; ``weights`` ``(n,)`` the joints' ranges. ``inf`` limits never bind."""

    def __init__(self, vmax, amax, winch: tuple[float, float] | None = None, weights=None,
                 priority: str = "vertical"):
        self.priority = priority
        self.vmax, self.amax = np.asarray(vmax, float), np.asarray(amax, float)
        w = np.ones_like(self.vmax) if weights is None else np.asarray(weights, float)
        self.weights = np.where(np.isfinite(w) & (w > 0), w, 1.0)
        self.winch_limits = None if winch is None else (float(winch[0]), float(winch[1]))
        self.reset()

    def reset(self) -> None:
        n = self.vmax.size
        self.k_h = self.k_v = self.k_w = 1.0
        self._env = {key: _Envelope(n) for key in ("vel_v", "acc_v", "vel_h", "acc_h")}
        self._winch_env = _Envelope(2)
        self._arm_last: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, qdot_v, qdot_h)
        self._winch_last: tuple[float, float, float | None] | None = None  # (t, offset, rate)
        self.cap = {"h": 1.0, "v": 1.0, "w": 1.0}  # the guard's upper bounds of the gains
        self._block = {key: _Block() for key in self.cap}  # the guard's current block per axis
        self._first: float | None = None
        self.swing_cap = {"w": 1.0, "v": 1.0, "h": 1.0}  # the swing check's caps
        self._shadows = (_Pendulum(), _Pendulum())  # (compensated, as off)
        self._hook_last: float | None = None
        self.lowest = 1.0  # the lowest gain since the reset (reports)

    # ---- the arm ----------------------------------------------------------------------------------
    def arm(self, jac: np.ndarray, delta: tuple[np.ndarray, np.ndarray], rate: tuple[np.ndarray, np.ndarray],
            now: float, error: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, float]:
        """``(k_h, k_v)`` for this tick. ``jac`` ``(3, n)`` at the last command; ``delta``/``rate`` the
        (horizontal, vertical) displacement [m] of full compensation and its velocity [m/s], robot frame;
        ``error`` the (horizontal, vertical) tracking error [m] of the last command (the guard), or None."""
        inv = _pinv(np.asarray(jac, float), self.weights)
        qdot_h, qdot_v = inv @ rate[0], inv @ rate[1]
        last, self._arm_last = self._arm_last, (float(now), qdot_v, qdot_h)
        if last is None or now <= last[0]:
            return self.k_h, self.k_v
        elapsed = float(now) - last[0]
        env = self._env
        with np.errstate(divide="ignore", invalid="ignore"):
            vel_v = env["vel_v"].update(qdot_v / self.vmax, elapsed)
            acc_v = env["acc_v"].update((qdot_v - last[1]) / elapsed / self.amax, elapsed)
            vel_h = env["vel_h"].update(qdot_h / self.vmax, elapsed)
            acc_h = env["acc_h"].update((qdot_h - last[2]) / elapsed / self.amax, elapsed)
        first, second = ((vel_v, acc_v), (vel_h, acc_h)) if self.priority == "vertical" else ((vel_h, acc_h),
                                                                                                (vel_v, acc_v))
        goal_1 = _gain(SHARE, np.maximum(*first))
        room_v, room_a = SHARE - goal_1 * first[0], SHARE - goal_1 * first[1]
        goal_2 = min(_gain(room_v, second[0]), _gain(room_a, second[1]))
        goal_v, goal_h = (goal_1, goal_2) if self.priority == "vertical" else (goal_2, goal_1)
        if error is not None:  # the guard: compensation the joints did not follow is given up
            goal_h = min(goal_h, self._guard("h", error[0], self.k_h * np.asarray(delta[0], float), now, elapsed))
            goal_v = min(goal_v, self._guard("v", error[1], self.k_v * np.asarray(delta[1], float), now, elapsed))
        goal_h, goal_v = min(goal_h, self.swing_cap["h"]), min(goal_v, self.swing_cap["v"])
        # a gain's own change moves the joints by k_dot * (J^+ d): keep that within RATE_SHARE of their speeds
        with np.errstate(divide="ignore", invalid="ignore"):
            move_h = float(np.max(np.abs(inv @ delta[0]) / self.vmax, initial=0.0))
            move_v = float(np.max(np.abs(inv @ delta[1]) / self.vmax, initial=0.0))
        if self.winch_limits is not None:  # the winch takes up what the arm's vertical gives up: slowly enough
            move_v = max(move_v, float(np.linalg.norm(delta[1])) / self.winch_limits[0])
        self.k_h = _approach(self.k_h, goal_h, elapsed, move_h)
        self.k_v = _approach(self.k_v, goal_v, elapsed, move_v)
        self.lowest = min(self.lowest, self.k_h, self.k_v)
        return self.k_h, self.k_v

    # ---- the winch --------------------------------------------------------------------------------
    def winch(self, offset: float, now: float, error: float | None = None) -> float:
        """``k_w`` for this tick: ``offset`` [m] is the rope that full heave compensation would add; ``error``
        [m] the last command's (the wanted rope less the commanded one; the guard), or None."""
        if self.winch_limits is None:
            return 1.0
        last = self._winch_last
        if last is None or now <= last[0]:
            self._winch_last = (float(now), float(offset), None if last is None else last[2])
            return self.k_w
        elapsed = float(now) - last[0]
        # the rope's rate, low-passed above the wave band (the offset carries the arm's measured tracking error)
        raw = (float(offset) - last[1]) / elapsed
        smooth = 1.0 - math.exp(-elapsed / SMOOTHING)
        rate = raw if last[2] is None else last[2] + smooth * (raw - last[2])
        self._winch_last = (float(now), float(offset), rate)
        vmax, amax = self.winch_limits
        share = np.array([rate / vmax, 0.0 if last[2] is None else (rate - last[2]) / elapsed / amax])
        peak = self._winch_env.update(np.nan_to_num(share), elapsed)
        goal = _gain(WINCH_SHARE, np.array([peak.max()]))
        if error is not None:
            goal = min(goal, self._guard("w", error, self.k_w * float(offset), now, elapsed))
        goal = min(goal, self.swing_cap["w"])
        self.k_w = _approach(self.k_w, goal, elapsed, abs(offset) / vmax)
        self.lowest = min(self.lowest, self.k_w)
        return self.k_w


    # ---- the hook's swing ---------------------------------------------------------------------------
    def hook(self, pivot, rope: float, pivot_off, rope_off: float, now: float) -> float:
        """The swing check: ``pivot``/``rope`` the tip (earth frame [m]) and rope length [m] as commanded this
        tick, ``pivot_off``/``rope_off`` without compensation. Returns the shadows' rms swing ratio."""
        comp, off = self._shadows[0].step(pivot, rope, now), self._shadows[1].step(pivot_off, rope_off, now)
        last, self._hook_last = getattr(self, "_hook_last", None), float(now)
        if self._first is None:
            self._first = float(now)
        if last is None or now <= last or now - self._first < SWING_START:
            return comp / off if off > 0 else 0.0
        elapsed = float(now) - last
        caps = self.swing_cap
        if comp > SWING_SHARE * off + 1e-3:  # all of it: the winch's, the arm's vertical and horizontal
            for a in caps:
                caps[a] = max(0.0, caps[a] - SWING_CUT * elapsed)
        else:
            for a in caps:
                caps[a] = min(1.0, caps[a] + RECOVER * elapsed)
        return comp / off if off > 0 else 0.0

    def _guard(self, axis: str, error, wanted, now: float, elapsed: float) -> float:
        """The cap of ``axis`` (``h``, ``v``, ``w``) after this tick's tracking ``error`` and the compensation
        ``wanted`` of the last command (see the module's docstring)."""
        if self._first is None:
            self._first = float(now)
        if now - self._first < GUARD_START:
            return self.cap[axis]
        block = self._block[axis]
        block.add(error, wanted, elapsed)
        if block.time >= GUARD_WINDOW:
            if math.sqrt(block.error / block.time) > GUARD * math.sqrt(block.wanted / block.time) + GUARD_FLOOR:
                self.cap[axis] *= CUT
            else:
                self.cap[axis] = min(1.0, self.cap[axis] + GUARD_RISE)
            self._block[axis] = _Block()
        return self.cap[axis]


def _gain(room, demand: np.ndarray) -> float:
    """The largest ``k`` in [0, 1] with ``k * demand <= room`` for every joint (``room`` scalar or per joint)."""
    room = np.maximum(np.broadcast_to(np.asarray(room, float), demand.shape), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(demand > 1e-12, room / demand, 1.0)
    return float(np.clip(np.nanmin(k, initial=1.0), 0.0, 1.0))


def _approach(k: float, goal: float, elapsed: float, move: float) -> float:
    """``k`` towards ``goal``: down at most ``RATE_SHARE / move`` per second, up at most ``RECOVER`` too."""
    fastest = RATE_SHARE / move if move > 1e-12 else math.inf
    step = fastest * elapsed if goal < k else min(fastest, RECOVER) * elapsed
    return float(np.clip(goal, k - step, k + step))
