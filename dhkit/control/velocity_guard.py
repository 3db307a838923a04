"""The velocity guard: a velocity-mode command moves the tool as commanded or less, never elsewhere (issue 19).

In velocity mode each tick's command starts at the measured joints ``theta_a`` and should move the tool
by the commanded step ``xdot_ds dt``. A solver's answer may not: at the workspace boundary or near a
singularity a global solver (or one cut short by its budget) may answer on another branch, and the
velocity limits alone only shorten that to one tick of joint motion, which on a UR5e is ~0.1 m of tool
motion in another direction. The guard stands between the solver and the command
(:meth:`VelocityGuard.check`, one call per tick):

1. **The command stream.** Every candidate is first limited (:func:`stream_limit`) to one tick of joint
   motion, ``v_max dt`` per joint, from ``theta_a`` *and* from the previous command ``q_prev``: the
   joint step from ``theta_a`` is shortened as a whole (its direction kept) until it fits both, then
   clamped to the position limits. A drive sees the command stream, so consecutive commands never differ
   by more than ``v_max dt``; the command never runs away from the joints either. Should ``theta_a``
   itself be further than a tick from ``q_prev`` (joints lagging), the step starts from the point of the
   stream's reach nearest ``theta_a``; then the hold (3c) may have to move the tool a little
   (towards the last command, at most the lag beyond one tick), and its reason says so. More than two
   ticks apart no command is within a tick of both: the joints win (``|q - theta_a| <= v_max dt`` is
   never broken) and the command holds at ``theta_a``.
2. **The step check.** A candidate is taken only if its tool step ``FK(q) - FK(theta_a)`` is at most
   ``|xdot dt| + STEP_SLACK`` long and at most 90 deg off the commanded direction (its component
   against ``xdot`` at most ``BACKWARD``); with no commanded translation (orientation only) only the
   length rule applies.
3. **Fallbacks**, in this order; the first candidate that passes rule 2 (after rule 1) is taken:

   a. ``damped``: a damped least-squares step at ``theta_a`` for the commanded step (and the commanded
      turn, with an orientation target), then the same shortened by halves (``HALVINGS`` times);
   b. ``slide``: the same for the commanded step less its component along the arm's weakest direction
      (the least singular direction of the position Jacobian: at the workspace boundary the outward
      normal), so the tool slides along the boundary;
   c. ``hold``: the point of rule 1 nearest ``theta_a`` (``theta_a`` itself when the joints follow).
4. **Events.** The first tick whose answer is not taken, after a spell of taken ones, carries the event
   ``velocity_guard`` (which fallback, and why); once the answers have been taken again for
   ``CLEAR_SECONDS`` of velocity steps, ``velocity_guard_clear``. Every tick not taken says why
   (:attr:`StepVerdict.reason`).
5. :meth:`VelocityGuard.reset` forgets the events' state (the controller's ``reset`` and ``sync``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhkit.errors import InvalidParameterError

STEP_SLACK = 1e-3  # [m] a taken step is at most this much longer than the commanded one
BACKWARD = 1e-9  # [m] the most a taken step may go against the commanded direction (rounding)
DAMPING = 0.05  # [fraction of the largest singular value] damping of the fallback steps
HALVINGS = 3  # a fallback step is also tried at 1/2, 1/4 and 1/8 of its length
CLEAR_SECONDS = 0.5  # [s] of taken answers before velocity_guard_clear
FALLBACKS = ("damped", "slide")  # rule 3 a and b, tried in this order before the hold
SOURCES = ("solver", *FALLBACKS, "hold")


@dataclass(frozen=True)
class GuardEvent:
    """The guard stepping in (``velocity_guard``) or standing back (``velocity_guard_clear``)."""

    event: str
    message: str


@dataclass(frozen=True)
class StepVerdict:
    """What the controller commands this tick. ``q`` ``(n,)`` inside the position limits.

    ``source``: one of :data:`SOURCES`; ``step`` ``(3,)`` [m] the tool step of ``q`` from ``theta_a``;
    ``commanded`` ``(3,)`` [m] ``xdot dt``; ``limited``: rule 1 shortened the taken candidate; ``reason``:
    why the solver's answer was not taken ("" when it was).
    """

    q: np.ndarray
    source: str
    step: np.ndarray
    commanded: np.ndarray
    limited: bool = False
    reason: str = ""
    event: GuardEvent | None = None


def stream_limit(theta_a, candidate, q_prev, max_step) -> tuple[np.ndarray, bool]:
    """Rule 1: ``(q, shortened)``, ``candidate`` ``(n,)`` moved back along its joint step from ``theta_a``
    until it is within ``max_step`` ``(n,)`` of both ``theta_a`` and ``q_prev`` (None: ``theta_a`` only).

    Joints lagging the last command by more than a tick (``theta_a`` out of ``q_prev``'s reach): the step
    starts from the reachable point nearest ``theta_a`` instead (per joint). More than two ticks apart (no
    command is within a tick of both: the joints were moved or reported otherwise), ``theta_a``: what the
    joints can do wins over the stream, and the command holds where they are."""
    theta_a = np.asarray(theta_a, dtype=float)
    candidate = np.asarray(candidate, dtype=float)
    max_step = np.asarray(max_step, dtype=float)
    lo, hi = theta_a - max_step, theta_a + max_step
    if q_prev is not None:
        q_prev = np.asarray(q_prev, dtype=float)
        lo, hi = np.maximum(lo, q_prev - max_step), np.minimum(hi, q_prev + max_step)
        if np.any(lo > hi):  # more than two ticks apart: hold where the joints are
            return theta_a.copy(), bool(np.any(theta_a != candidate))
    base = np.clip(theta_a, lo, hi)
    d = candidate - theta_a
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(d > 0, (hi - base) / d, np.where(d < 0, (lo - base) / d, np.inf))
    s = float(np.clip(room.min(initial=np.inf), 0.0, 1.0))
    if s >= 1.0 and np.array_equal(base, theta_a):
        return candidate.copy(), False
    return np.clip(base + s * d, lo, hi), True


def lagging(theta_a, q_prev, max_step) -> bool:
    """True when the joints ``theta_a`` are further than one tick ``max_step`` from the last command."""
    return q_prev is not None and bool(np.any(np.abs(np.asarray(theta_a) - np.asarray(q_prev)) > max_step))


class VelocityGuard:
    """Checks each velocity-mode command against the commanded tool step (see the module docstring)."""

    def __init__(self, robot, *, slack: float = STEP_SLACK, clear_seconds: float = CLEAR_SECONDS,
                 fallbacks: tuple[str, ...] = FALLBACKS):
        unknown = [f for f in fallbacks if f not in FALLBACKS]
        if unknown:
            raise InvalidParameterError(f"fallbacks {unknown} are not among {', '.join(FALLBACKS)}")
        self.robot = robot
        self.fallbacks = tuple(fallbacks)
        self.slack = float(slack)
        self.clear_seconds = float(clear_seconds)
        self.reset()

    def reset(self) -> None:
        """Forget whether the guard was stepping in (no event is owed)."""
        self._active = False
        self._clear_for = 0.0  # [s] of taken answers since the guard last stepped in
        self.guarded = 0  # ticks whose answer was not taken since the last reset (for reports)

    @property
    def active(self) -> bool:
        """True between a ``velocity_guard`` event and its ``velocity_guard_clear``."""
        return self._active

    # ---- the decision ------------------------------------------------------------------------------
    def check(self, theta_a, candidate, xdot, dt: float, *, q_prev=None, rotation=None, weight: float = 0.0,
              turn: float = 1.0) -> StepVerdict:
        """The command for this tick: ``candidate`` ``(n,)`` (the solver's, already inside the limits) or a
        fallback, all from the measured ``theta_a`` ``(n,)`` for the commanded tool velocity ``xdot``
        ``(3,)`` [m/s] over ``dt`` [s]; ``q_prev`` the previous command (None: the first).

        ``rotation`` ``(3, 3)``, ``weight`` [m/rad] and ``turn`` (the share of the way to ``rotation`` to
        turn this tick): the orientation target of the solve, for the damped fallback.
        """
        robot = self.robot
        theta_a = robot.clamp(np.asarray(theta_a, dtype=float))
        max_step = robot.velocity_limit * dt
        commanded = np.asarray(xdot, dtype=float) * dt
        q, limited = stream_limit(theta_a, robot.clamp(np.asarray(candidate, dtype=float)), q_prev, max_step)
        q = robot.clamp(q)
        x_a, x_q = robot.fk_batch(np.stack([theta_a, q]))
        ok, why = self._passes(x_q - x_a, commanded)
        if ok:
            return self._taken(StepVerdict(q, "solver", x_q - x_a, commanded, limited), dt)
        reason = f"solver's answer {why}"
        for source, steps in self._fallbacks(theta_a, commanded, max_step, rotation, weight, turn):
            qs = [robot.clamp(stream_limit(theta_a, robot.clamp(c), q_prev, max_step)[0]) for c in steps]
            xs = robot.fk_batch(np.stack(qs)) - x_a
            for q_f, step in zip(qs, xs):
                if self._passes(step, commanded)[0]:
                    return self._guarded(StepVerdict(q_f, source, step, commanded, reason=reason))
        q_h = robot.clamp(stream_limit(theta_a, theta_a, q_prev, max_step)[0])
        step = robot.fk_batch(q_h[None])[0] - x_a
        if lagging(theta_a, q_prev, max_step):
            reason += "; the joints lag the last command by more than a tick: as near them as the stream allows"
        return self._guarded(StepVerdict(q_h, "hold", step, commanded, reason=reason))

    def _passes(self, step: np.ndarray, commanded: np.ndarray) -> tuple[bool, str]:
        """Rule 2: ``(ok, what was wrong)`` for a tool ``step`` ``(3,)`` against ``commanded`` ``(3,)``."""
        length, wanted = float(np.linalg.norm(step)), float(np.linalg.norm(commanded))
        if length > wanted + self.slack:
            return False, f"moved the tool {length * 1e3:.1f} mm for a commanded {wanted * 1e3:.1f} mm"
        if wanted > 0 and float(step @ commanded) / wanted < -BACKWARD:
            angle = np.degrees(np.arccos(np.clip(step @ commanded / max(length * wanted, 1e-300), -1.0, 1.0)))
            return False, f"moved the tool {angle:.0f} deg off the commanded direction"
        return True, ""

    def _fallbacks(self, theta_a, commanded, max_step, rotation, weight, turn):
        """Rule 3 a and b, those in :attr:`fallbacks`: ``(source, [candidates (n,)])``, longest step first."""
        robot = self.robot
        jac = robot.jacobian(theta_a)
        position = jac[:3] * max_step  # joints in ticks at their velocity limit: one unit each
        rows, residual = position, commanded
        if rotation is not None and weight > 0:
            import pinocchio as pin

            now = robot.fk(theta_a)[:3, :3]
            rows = np.vstack([position, weight * jac[3:] * max_step])
            residual = np.concatenate([commanded, weight * turn * pin.log3(rotation @ now.T)])
        for source in self.fallbacks:
            if source == "damped":
                du = damped_step(rows, residual, self._free(theta_a))
            elif source == "slide":  # the position step without its part along the weakest direction
                weakest = np.linalg.svd(position, full_matrices=False)[0][:, -1]
                du = damped_step(position, commanded - (commanded @ weakest) * weakest, self._free(theta_a))
            else:
                continue
            du /= max(1.0, float(np.max(np.abs(du), initial=0.0)))  # within one tick of every joint
            yield source, [theta_a + du * max_step * 0.5**k for k in range(HALVINGS + 1)]

    def _free(self, q):
        """``(lower_free, upper_free)`` ``(n,)`` booleans: the joint may move down / up (not on that limit)."""
        span = np.maximum(self.robot.upper - self.robot.lower, 1e-12)
        return q > self.robot.lower + 1e-9 * span, q < self.robot.upper - 1e-9 * span

    # ---- the events --------------------------------------------------------------------------------
    def _taken(self, verdict: StepVerdict, dt: float) -> StepVerdict:
        if not self._active:
            return verdict
        self._clear_for += dt
        if self._clear_for < self.clear_seconds - 1e-9:
            return verdict
        self._active = False
        event = GuardEvent("velocity_guard_clear", "the solver's answers move the tool as commanded again")
        return StepVerdict(verdict.q, verdict.source, verdict.step, verdict.commanded, verdict.limited, event=event)

    def _guarded(self, verdict: StepVerdict) -> StepVerdict:
        self.guarded += 1
        self._clear_for = 0.0
        if self._active:
            return verdict
        self._active = True
        action = {"damped": "a damped step", "slide": "sliding along the boundary", "hold": "holding"}[verdict.source]
        event = GuardEvent("velocity_guard", f"velocity guard: {verdict.reason}; {action} instead")
        return StepVerdict(verdict.q, verdict.source, verdict.step, verdict.commanded, verdict.limited,
                           verdict.reason, event)


def damped_step(jac: np.ndarray, residual: np.ndarray, free=None, damping: float = DAMPING) -> np.ndarray:
    """The damped least-squares step ``J^T (J J^T + lambda^2 I)^-1 r`` ``(n,)`` for ``jac`` ``(k, n)``,
    ``lambda`` = ``damping`` times ``jac``'s largest singular value (a step that stays small near a
    singularity). ``free`` ``(lower_free, upper_free)``: a joint that would step through a limit it sits on
    is left out and the step solved again without it (the active set)."""
    n = jac.shape[1]
    moving = np.ones(n, dtype=bool)
    du = np.zeros(n)
    for _ in range(n + 1):
        sub = jac[:, moving]
        sigma = float(np.linalg.norm(sub, 2)) if sub.size else 0.0
        du = np.zeros(n)
        if sigma == 0.0:
            return du
        gram = sub @ sub.T + (damping * sigma) ** 2 * np.eye(jac.shape[0])
        du[moving] = sub.T @ np.linalg.solve(gram, residual)
        if free is None:
            return du
        blocked = moving & (((du < 0) & ~free[0]) | ((du > 0) & ~free[1]))
        if not blocked.any():
            return du
        moving &= ~blocked
    return du
