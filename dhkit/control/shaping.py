"""Anti-sway for a hanging load: input shaping of the tip command and feedback damping of the hook swing.

The hook on a rope of length ``L`` swings like a pendulum, ``omega = sqrt(g / L)`` [rad/s]. Two ways to
keep it still are offered (``METHODS``):

- **Input shaping** (``zv``, ``zvd``, ``ei``): the operator's tip command ``u(t)`` (the velocity
  ``xdot_ds`` in velocity mode, the target ``x_ds`` in position mode) is replaced by the sum of delayed
  copies ``sum_i A_i u(t - t_i)`` (Singer and Seering 1990; Singhose, Seering and Singer 1994). The
  impulses ``(A_i, t_i)`` come from the textbook formulas for the damped frequency of the current rope
  length, recomputed every tick from the measured winch joint, so a winch that pays out retunes the
  shaper. No constant is fitted to the crane: the shapers are exact for a linear pendulum.

  ========  ================================================  ================
  shaper    amplitudes (``K = exp(-zeta pi / sqrt(1 - zeta²))``)  duration
  ========  ================================================  ================
  ZV        ``1, K`` over ``1 + K``                            half a period
  ZVD       ``1, 2K, K²`` over ``(1 + K)²``                     one period
  EI        ``(1 + V)/4, (1 - V)/2, (1 + V)/4`` (``V = 5 %``)    one period
  ========  ================================================  ================

- **Feedback damping** (``feedback``): from the measured swing ``phi`` (the hook's horizontal offset
  from below the tip over the rope length, robot frame) the tip's velocity command gets
  ``2 zeta_d sqrt(g L) phi``: moving the tip towards the hook. For the linearised pendulum
  ``L phi'' = -g phi - a_tip`` this adds the damping ``2 zeta_d omega phi'`` (``zeta_d = 0.5`` by
  default, a choice from theory: the swing decays by ``exp(-pi)`` per period). The measurement comes
  from the plant (a real crane would use a camera or rope-angle sensor); without one the feedback does
  nothing and says so in its status. It acts on at most 0.2 rad of swing (the small-angle model's
  range) and leaves less than 2 mrad alone (so a released stick can stop). In position mode the same
  velocity is integrated into an offset of the target that leaks away with a time constant of two
  periods (the tip returns to where the operator put it).

Neither changes the Controller's limits: what the shaper or the damping asks for goes through the same
clamp to the position and velocity limits as any other command.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from dhkit.errors import InvalidParameterError

METHODS = ("off", "zv", "zvd", "ei", "feedback")
SHAPERS = ("zv", "zvd", "ei")
G = 9.80665  # [m/s²]
EI_TOLERANCE = 0.05  # the EI shaper's tolerated residual vibration V (the usual 5 %)
FEEDBACK_ZETA = 0.5  # damping ratio the feedback aims for
FEEDBACK_DEADBAND = 2e-3  # [rad] a swing smaller than this is left alone (lets a released stick hold)
FEEDBACK_STALE = 0.25  # [s] a swing measurement older than this is not used
FEEDBACK_MAX_ANGLE = 0.2  # [rad] the feedback acts on at most this swing (the small-angle model's range)
MIN_LENGTH = 0.5  # [m] the shortest pendulum the shaper tunes for


def pendulum_frequency(length: float) -> float:
    """``omega = sqrt(g / L)`` [rad/s] of a pendulum of ``length`` [m]."""
    if not (math.isfinite(length) and length > 0):
        raise InvalidParameterError(f"pendulum length must be a finite value > 0 m, got {length}")
    return math.sqrt(G / length)


def shaper_impulses(method: str, omega: float, zeta: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes ``(k,)`` (summing to one) and times ``(k,)`` [s] of a ZV, ZVD or EI shaper.

    ``omega`` [rad/s] is the undamped natural frequency, ``zeta`` the damping ratio (0 <= zeta < 1)."""
    if method not in SHAPERS:
        raise InvalidParameterError(f"shaper '{method}' is not one of {', '.join(SHAPERS)}")
    if not (math.isfinite(omega) and omega > 0):
        raise InvalidParameterError(f"omega must be a finite value > 0 rad/s, got {omega}")
    if not (math.isfinite(zeta) and 0.0 <= zeta < 1.0):
        raise InvalidParameterError(f"zeta must be in [0, 1), got {zeta}")
    wd = omega * math.sqrt(1.0 - zeta * zeta)
    half = math.pi / wd  # half the damped period
    k = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))
    if method == "zv":
        amp = np.array([1.0, k]) / (1.0 + k)
        times = np.array([0.0, half])
    elif method == "zvd":
        amp = np.array([1.0, 2.0 * k, k * k]) / (1.0 + k) ** 2
        times = np.array([0.0, half, 2.0 * half])
    else:  # EI (Singhose et al. 1994), the undamped form; exact amplitudes for V, times at 0, T/2, T
        v = EI_TOLERANCE
        amp = np.array([(1.0 + v) / 4.0, (1.0 - v) / 2.0, (1.0 + v) / 4.0])
        times = np.array([0.0, half, 2.0 * half])
    return amp, times


def residual_vibration(amplitudes, times, omega: float, zeta: float = 0.0) -> float:
    """The shaper's residual vibration at ``omega``: the swing left after the impulses, over the swing a
    single unit impulse leaves (0: cancelled, 1: as unshaped). The standard percentage-vibration formula."""
    amp, t = np.asarray(amplitudes, float), np.asarray(times, float)
    wd = omega * math.sqrt(1.0 - zeta * zeta)
    decay = np.exp(zeta * omega * (t - t[-1]))
    c = float(np.sum(amp * decay * np.cos(wd * t)))
    s = float(np.sum(amp * decay * np.sin(wd * t)))
    return math.hypot(c, s)


@dataclass(frozen=True)
class SwingMeasurement:
    """The hook's swing at time ``t`` [s]: ``angle`` ``(2,)`` [rad], the hook's horizontal offset from
    straight below the rope's top over the rope length (robot frame x, y; small angles), and its ``rate``
    ``(2,)`` [rad/s]; ``length`` [m] the rope length (None: unknown)."""

    t: float
    angle: np.ndarray
    rate: np.ndarray
    length: float | None = None

    @classmethod
    def from_plant(cls, state) -> SwingMeasurement | None:
        """From a :class:`~dhkit.sim.plant.PlantState`: its swing hinges (about x, then y) turned into
        offsets (a turn ``a`` about x moves the hook along +y by ``sin a``, a turn ``b`` about y along
        -x by ``sin b``); None when the plant has no hanging hook."""
        if state.swing is None:
            return None
        a, b = float(state.swing[0]), float(state.swing[1])
        ra, rb = float(state.swing_rate[0]), float(state.swing_rate[1])
        angle = np.array([-math.cos(a) * math.sin(b), math.sin(a)])
        rate = np.array([math.sin(a) * math.sin(b) * ra - math.cos(a) * math.cos(b) * rb, math.cos(a) * ra])
        return cls(float(state.t), angle, rate, state.rope_length)


@dataclass(frozen=True)
class SwayStatus:
    """What the status line shows: the method, the rope length [m] and frequency [rad/s] it is tuned
    for, the period [s] and the shaper's delay [s] (0 for feedback); ``message`` when something is off."""

    method: str
    rope_length: float | None
    omega: float | None
    period: float | None
    delay: float
    message: str = ""

    def as_dict(self) -> dict:
        return {"method": self.method, "rope_length": self.rope_length, "omega": self.omega,
                "period": self.period, "delay": self.delay, "message": self.message}


class InputShaper:
    """A time-varying shaper of a vector signal: ``shape(u, t, omega)`` returns ``sum_i A_i u(t - t_i)``
    for the impulses of ``omega`` given now, ``u`` held constant between calls (a tick's zero-order hold).

    Before the first call the signal was ``before``: ``"zero"`` (a velocity: the robot was at rest) or
    ``"first"`` (a target: the robot stood at the first one, so a constant target passes unchanged)."""

    def __init__(self, method: str, zeta: float = 0.0, before: str = "zero"):
        if method not in SHAPERS:
            raise InvalidParameterError(f"shaper '{method}' is not one of {', '.join(SHAPERS)}")
        if before not in ("zero", "first"):
            raise InvalidParameterError(f"before must be 'zero' or 'first', got '{before}'")
        self.method, self.zeta, self.before = method, float(zeta), before
        self._before: np.ndarray | None = None
        self._history: deque[tuple[float, np.ndarray]] = deque()  # (t, u) from t on, oldest first
        self.delay = 0.0

    def reset(self) -> None:
        self._history.clear()
        self._before = None
        self.delay = 0.0

    def _value_at(self, t: float) -> np.ndarray:
        value = self._before
        for ti, ui in self._history:  # short: a few periods at the tick rate
            if ti <= t + 1e-12:
                value = ui
            else:
                break
        return value

    def shape(self, u, t: float, omega: float) -> np.ndarray:
        u = np.array(u, dtype=float)
        if self._history and t < self._history[-1][0]:
            self.reset()  # time went back: a new run
        if not self._history and self._before is None:
            self._before = np.zeros_like(u) if self.before == "zero" else u.copy()
        self._history.append((float(t), u))
        amp, times = shaper_impulses(self.method, omega, self.zeta)
        self.delay = float(times[-1])
        out = np.zeros_like(u)
        for a, ti in zip(amp, times):
            out = out + a * self._value_at(t - ti)
        # forget what no impulse can reach any more (keep one sample older than the longest delay)
        while len(self._history) > 1 and self._history[1][0] <= t - self.delay - 1.0:
            self._before = self._history.popleft()[1]
        return out


class AntiSway:
    """The Controller's anti-sway stage: one of ``METHODS``, tuned from the rope length each tick.

    ``length_offset`` [m] is added to the measured rope length (the hook's own distance below the rope's
    end); ``length_scale`` multiplies the length the shaper is tuned for (1: the true length; the sway
    report's robustness runs use 0.8 and 1.2). ``zeta`` is the swing's damping ratio (the plant's is 0)."""

    def __init__(self, method: str = "off", *, zeta: float = 0.0, length_scale: float = 1.0,
                 length_offset: float = 0.0, feedback_zeta: float = FEEDBACK_ZETA, default_length: float = 10.0):
        if method not in METHODS:
            raise InvalidParameterError(f"anti-sway '{method}' is not one of {', '.join(METHODS)}")
        for name, value in (("length_scale", length_scale), ("default_length", default_length)):
            if not (math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"{name} must be a finite value > 0, got {value}")
        if not (math.isfinite(feedback_zeta) and 0 < feedback_zeta <= 2):
            raise InvalidParameterError(f"feedback_zeta must be in (0, 2], got {feedback_zeta}")
        self.method = method
        self.zeta = float(zeta)
        self.length_scale = float(length_scale)
        self.length_offset = float(length_offset)
        self.feedback_zeta = float(feedback_zeta)
        self.length = float(default_length)  # [m] the pendulum length last seen
        self._shaper = InputShaper(method, zeta) if method in SHAPERS else None
        self._shaped_mode: str | None = None
        self._swing: SwingMeasurement | None = None
        self._swing_t: float | None = None
        self._offset = np.zeros(3)  # position mode feedback: the target's offset [m]
        self._message = ""

    # ---- inputs -----------------------------------------------------------------------------------
    def set_rope(self, rope_length: float | None) -> None:
        """The measured rope length [m] (the winch joint); None keeps the last one."""
        if rope_length is not None and math.isfinite(rope_length):
            self.length = max(MIN_LENGTH, float(rope_length) + self.length_offset)

    def receive_swing(self, swing: SwingMeasurement | None, now: float | None = None) -> None:
        """A swing measurement received at ``now`` [s] on the controller's clock (default: its own ``t``)."""
        self._swing = swing
        self._swing_t = None if swing is None else (float(swing.t) if now is None else float(now))
        if swing is not None and swing.length is not None:
            self.set_rope(swing.length)

    def reset(self) -> None:
        if self._shaper is not None:
            self._shaper.reset()
            self._shaper.before = "zero"  # as built; the next command's mode sets it (_mode_switch)
        self._offset = np.zeros(3)
        self._shaped_mode = None
        self._message = ""

    @property
    def omega(self) -> float:
        """The frequency the method is tuned for [rad/s] (the rope length times ``length_scale``)."""
        return pendulum_frequency(self.length * self.length_scale)

    # ---- the command ------------------------------------------------------------------------------
    def _mode_switch(self, mode: str) -> None:
        if self._shaped_mode != mode:  # a shaped target and a shaped velocity do not mix
            self.reset()
            self._shaped_mode = mode
            if self._shaper is not None:
                self._shaper.before = "zero" if mode == "velocity" else "first"

    def velocity(self, xdot, t: float, dt: float) -> np.ndarray:
        """The velocity-mode tip command ``xdot_ds`` ``(3,)`` [m/s] with anti-sway applied."""
        xdot = np.asarray(xdot, dtype=float)
        if self.method == "off":
            return xdot
        self._mode_switch("velocity")
        if self._shaper is not None:
            return self._shaper.shape(xdot, t, self.omega)
        return xdot + self._feedback(t)

    def target(self, x_ds, t: float, dt: float) -> np.ndarray:
        """The position-mode tip target ``x_ds`` ``(3,)`` [m] with anti-sway applied."""
        x_ds = np.asarray(x_ds, dtype=float)
        if self.method == "off":
            return x_ds
        self._mode_switch("position")
        if self._shaper is not None:
            return self._shaper.shape(x_ds, t, self.omega)
        leak = dt / (2.0 * 2.0 * math.pi / self.omega)
        self._offset = self._offset * (1.0 - min(leak, 1.0)) + self._feedback(t) * dt
        return x_ds + self._offset

    def _feedback(self, t: float) -> np.ndarray:
        sw = self._swing
        if sw is None:
            self._message = "feedback: no swing measurement"
            return np.zeros(3)
        if t - self._swing_t > FEEDBACK_STALE:
            self._message = "feedback: swing measurement stale"
            return np.zeros(3)
        self._message = ""
        angle = np.asarray(sw.angle, dtype=float)
        size = float(np.hypot(*angle))
        if size < FEEDBACK_DEADBAND:
            return np.zeros(3)
        if size > FEEDBACK_MAX_ANGLE:  # beyond the linear model: push no harder than at its edge
            angle = angle * (FEEDBACK_MAX_ANGLE / size)
            self._message = f"feedback: swing {math.degrees(size):.0f} deg beyond the linear range"
        gain = 2.0 * self.feedback_zeta * math.sqrt(G * self.length)  # [m/s per rad]
        return np.array([gain * angle[0], gain * angle[1], 0.0])

    def status(self) -> SwayStatus:
        if self.method == "off":
            return SwayStatus("off", self.length, None, None, 0.0)
        omega = self.omega
        delay = self._shaper.delay if self._shaper is not None else 0.0
        if self._shaper is not None and delay == 0.0:
            delay = float(shaper_impulses(self.method, omega, self.zeta)[1][-1])
        return SwayStatus(self.method, self.length, omega, 2.0 * math.pi / omega, delay, self._message)

    def describe(self) -> str:
        """One line for a status display: method, rope length and the frequency it is tuned for."""
        st = self.status()
        if st.method == "off":
            return "anti-sway off"
        text = (f"anti-sway {st.method}: rope {st.rope_length:.1f} m, tuned for {st.omega:.3f} rad/s "
                f"(period {st.period:.2f} s)")
        if self.length_scale != 1.0:
            text += f", length x{self.length_scale:g}"
        if st.delay:
            text += f", shaper delay {st.delay:.2f} s"
        return text + (f"; {st.message}" if st.message else "")


def check_method(method: str, what: str = "--anti-sway") -> str:
    """``method`` if it is one of ``METHODS``, else one clear error naming ``what``."""
    if method not in METHODS:
        raise InvalidParameterError(f"{what} '{method}' is not one of {', '.join(METHODS)}")
    return method


def has_hanging_hook(robot) -> bool:
    """Whether ``robot`` carries a hook on a rope: a sub-chain kept vertical (``orientation="world"``),
    the only load that sways and so the only one anti-sway acts on."""
    sub = robot.end_effector
    return sub is not None and sub.orientation == "world"


def anti_sway_for(robot, method: str, what: str = "--anti-sway") -> AntiSway | None:
    """``method`` checked and turned into ``robot``'s :class:`AntiSway` (None for ``off``), tuned for the
    hook's home rope length until the winch is measured; a robot without a hanging hook is refused."""
    check_method(method, what)
    if method == "off":
        return None
    if not has_hanging_hook(robot):
        raise InvalidParameterError(f"{what} {method}: robot '{robot.name}' has no hanging hook")
    return AntiSway(method, default_length=float(robot.end_effector.home[0]))


__all__ = ["METHODS", "SHAPERS", "AntiSway", "anti_sway_for", "check_method", "has_hanging_hook", "InputShaper",
           "SwayStatus", "SwingMeasurement", "pendulum_frequency", "residual_vibration", "shaper_impulses"]
