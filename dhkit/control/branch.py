"""The branch guard: a position-mode arm stays on its inverse-kinematics branch (issue 15).

Most targets have several joint solutions (elbow up or down, base turned by half a turn). A solver
is free to return any of them, and one cut short by its time budget may return a half-finished
answer on another branch; commanding it swings the arm through the workspace while the tool is far
from where it was told to be. The guard sits between the solver and the velocity limits and decides,
each tick, which joints the controller moves towards (the *wanted* joints):

1. **Continuity.** The solver's answer is handed over only if the straight joint-space move from the
   last command ``q_last`` to it keeps the tool near the target: along the segment the tool's
   distance to the target never exceeds the larger of the two ends' by more than a slack
   (:meth:`BranchGuard.continuous`). A change of branch fails this test: half-way through, the tool
   is far away.
2. **Nearness.** An answer further than ``NEAR_TICKS`` ticks of joint motion from ``q_last`` (the
   arm is still approaching the path, or the target jumped) is compared with the best answer near
   ``q_last``; when that one is as good (within ``slack``), it is taken: near answers are preferred,
   so an approach from far away ends on the branch nearest to where the arm is. Above 50 Hz "near"
   is ``NEAR_SECONDS`` of joint motion (the same two ticks of 50 Hz), not ever fewer milliseconds: at
   500 Hz two ticks are closer than a solver's answers scatter, and the comparison ran on most ticks.
3. **Cut solves.** A solve cut by its budget (``time_limit``) hands its answer over only if it is
   continuous, near, and at least as good as the best answer near ``q_last``.
4. **Local answer.** When the solver's answer is not taken, the controller takes the best answer
   near ``q_last`` instead: a few damped least-squares steps from ``q_last`` inside the joint limits
   (:func:`local_refine`). Every step lowers the error, so the tool only ever approaches the target
   (the steps may pass through a stretched-out singularity onto the neighbouring branch, which is a
   continuous move, not a swing); never worse than repeating ``q_last``.
5. **Deliberate change of branch.** Only when the current branch cannot reach (its local answer stays
   more than :attr:`GuardLimits.reach` from the target) while the solver, not cut short, keeps
   offering an answer elsewhere that does reach (within ``reach``, and better by
   :attr:`GuardLimits.gain`), for
   :attr:`GuardLimits.evidence_ticks` consecutive ticks, does the guard start a change of branch: the
   arm moves to that answer along a straight joint-space line at ``speed`` times its velocity limits,
   announced by the events ``branch_change`` (start) and ``branch_changed`` (arrived).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SEGMENT_SAMPLES = 8  # points on the joint-space segment at which the tool's error is checked
LOCAL_ITERATIONS = 8  # damped least-squares steps of the local answer
LOCAL_TRUST = 0.1  # [fraction of each joint's range] the most one local step moves a joint
LOCAL_DAMPING = 1e-4  # [fraction of |J|^2] Levenberg-Marquardt damping of the local steps
NEAR_TICKS = 2.0  # an answer the joints reach within this many ticks is near: taken without comparison ...
NEAR_SECONDS = 0.04  # [s] ... or within this long (2 ticks at 50 Hz): "near" the same at any rate above 50 Hz
ARRIVED = 1e-6  # [fraction of each joint's range] a change of branch has arrived this close to its goal


@dataclass(frozen=True)
class GuardLimits:
    """The guard's thresholds, in metres (derived from the robot by :meth:`for_robot`).

    ``slack`` [m]: how far the tool may bulge away from the target along an accepted move beyond the
    larger end error (plus ``bulge`` times that error); ``reach`` [m]: a local answer further than
    this from the target means the branch cannot reach it; ``gain`` [m]: how much better the other
    branch's answer must be; ``evidence_ticks``: for how many consecutive ticks; ``speed``: the share
    of the velocity limits a change of branch moves at.
    """

    slack: float
    reach: float
    gain: float
    bulge: float = 0.0
    evidence_ticks: int = 10
    speed: float = 0.5

    @classmethod
    def for_robot(cls, robot, tolerance: float) -> GuardLimits:
        scale = float(robot.workspace.scale)  # the workspace box diagonal [m]
        return cls(slack=max(5 * tolerance, 2e-4 * scale), reach=max(10 * tolerance, 1e-3 * scale),
                   gain=max(20 * tolerance, 5e-3 * scale))


@dataclass(frozen=True)
class BranchEvent:
    """A change of branch starting (``branch_change``) or done (``branch_changed``), for a status event."""

    event: str
    message: str


@dataclass(frozen=True)
class Verdict:
    """What the controller moves towards this tick. ``q`` ``(n,)`` the wanted joints (inside the limits).

    ``source``: ``solver`` (its answer was handed over), ``local`` (the best answer near the last
    command), ``branch_change`` (a deliberate change of branch is under way); ``speed`` the share of
    the velocity limits to move at; ``error`` [m] the tool's distance to the target at ``q``;
    ``reason`` why the solver's answer was not taken ("" when it was).
    """

    q: np.ndarray
    source: str
    error: float
    speed: float = 1.0
    reason: str = ""
    event: BranchEvent | None = None


class BranchGuard:
    """Keeps a position-mode arm on its branch (see the module docstring); one per controller."""

    def __init__(self, robot, limits: GuardLimits):
        self.robot = robot
        self.limits = limits
        self._span = np.maximum(robot.upper - robot.lower, 1e-12)
        self.reset()

    def reset(self) -> None:
        """Forget the evidence and any change of branch under way (the arm was synced or reset)."""
        self._evidence = 0
        self._goal: np.ndarray | None = None

    @property
    def changing(self) -> bool:
        """True while a deliberate change of branch is under way."""
        return self._goal is not None

    # ---- the decision ------------------------------------------------------------------------------
    def check(self, q_last, target, answer, *, cut: bool, max_step, rotation=None, weight: float = 0.0,
              dt: float | None = None) -> Verdict:
        """The wanted joints for ``target`` ``(3,)`` given the last command ``q_last`` and the solver's
        ``answer`` ``(n,)`` (inside the limits); ``cut``: the solve stopped at its time limit;
        ``max_step`` ``(n,)``: how far each joint moves in one tick at its velocity limit; ``dt`` [s] the
        tick (None: "near" is ``NEAR_TICKS`` ticks whatever the rate).

        ``rotation`` ``(3, 3)`` and ``weight`` [m/rad]: the orientation target, when there is one.
        """
        q_last = np.asarray(q_last, dtype=float)
        if self._goal is not None:
            return self._continue_change(q_last, target, rotation, weight)
        answer = np.asarray(answer, dtype=float)
        # both ends and the segment's inner points in one batch FK (a third of three calls' time at 500 Hz)
        errors = tool_errors(self.robot, np.vstack([q_last, answer, segment(q_last, answer)]), target, rotation,
                             weight)
        e_last, e_answer = float(errors[0]), float(errors[1])
        continuous = self._within_bound(errors[2:], e_last, e_answer)
        with np.errstate(divide="ignore", invalid="ignore"):
            ticks = np.where(max_step > 0, np.abs(answer - q_last) / max_step, np.inf * (answer != q_last))
        near_ticks = NEAR_TICKS if dt is None else max(NEAR_TICKS, NEAR_SECONDS / dt)
        near = bool(np.nan_to_num(ticks, nan=0.0).max(initial=0.0) <= near_ticks)
        if continuous and near and not cut:
            self._evidence = 0
            return Verdict(answer, "solver", e_answer)
        q_local, e_local = local_refine(self.robot, q_last, target, rotation, weight)
        as_good = e_answer <= e_local if cut else e_answer < e_local - self.limits.slack
        if continuous and as_good and (near or not cut):
            self._evidence = 0  # a cut answer as good as the best near one, or a far one clearly better
            return Verdict(answer, "solver", e_answer)
        if not continuous:
            reason = "solve cut by its time budget" if cut else "solver's answer is on another branch"
        elif cut:
            reason = "solve cut by its time budget: the best answer near the last command is better"
        else:
            reason = "a nearer answer is as good"
        other_branch = not continuous and not cut
        reaches = e_answer <= self.limits.reach < e_local and e_answer < e_local - self.limits.gain
        if other_branch and reaches:  # the current branch cannot reach, the other one can
            self._evidence += 1
            if self._evidence >= self.limits.evidence_ticks:
                return self._start_change(q_last, answer, e_local, e_answer, target, rotation, weight)
        else:
            self._evidence = 0
        return Verdict(q_local, "local", e_local, reason=reason)

    def continuous(self, q_last, answer, target, e_last: float, e_answer: float, rotation=None,
                   weight: float = 0.0) -> bool:
        """True if the straight move ``q_last -> answer`` keeps the tool within the larger end error
        (times ``1 + bulge``) plus ``slack`` of the target at every sampled point."""
        return self._within_bound(tool_errors(self.robot, segment(q_last, answer), target, rotation, weight),
                                  e_last, e_answer)

    def _within_bound(self, errors: np.ndarray, e_last: float, e_answer: float) -> bool:
        bound = (1.0 + self.limits.bulge) * max(e_last, e_answer) + self.limits.slack
        return bool(np.all(errors <= bound))

    # ---- a deliberate change of branch --------------------------------------------------------------
    def _start_change(self, q_last, goal, e_local, e_goal, target, rotation, weight) -> Verdict:
        self._goal, self._evidence = goal.copy(), 0
        moved = np.degrees(np.max(np.abs(goal - q_last) * self.robot.revolute)) if self.robot.revolute.any() else 0
        message = (
            f"the current branch cannot reach the target (best {e_local * 1000:.0f} mm away); changing branch "
            f"to reach it within {e_goal * 1000:.0f} mm at {self.limits.speed:.0%} of the joint speed limits "
            f"(largest joint move {moved:.0f} deg)"
        )
        return Verdict(self._goal.copy(), "branch_change", e_goal, self.limits.speed, "changing branch",
                       BranchEvent("branch_change", message))

    def _continue_change(self, q_last, target, rotation, weight) -> Verdict:
        goal = self._goal
        error = tool_error(self.robot, goal, target, rotation, weight)
        if np.all(np.abs(goal - q_last) <= ARRIVED * self._span):
            self._goal = None
            return Verdict(goal, "branch_change", error, reason="branch changed",
                           event=BranchEvent("branch_changed", "the change of branch is done; tracking again"))
        return Verdict(goal.copy(), "branch_change", error, self.limits.speed, "changing branch")


# ---- kinematics helpers ------------------------------------------------------------------------------
_SEGMENT_S = np.linspace(0.0, 1.0, SEGMENT_SAMPLES + 1)[1:-1, None]
_SEGMENT_S.setflags(write=False)


def segment(q_last: np.ndarray, answer: np.ndarray) -> np.ndarray:
    """``(SEGMENT_SAMPLES - 1, n)``: the inner points of the straight joint-space move ``q_last -> answer``."""
    return q_last[None] + _SEGMENT_S * (answer - q_last)[None]


def tool_errors(robot, qs: np.ndarray, target, rotation=None, weight: float = 0.0) -> np.ndarray:
    """``(N,)`` [m]: the tool's distance to ``target`` at rows ``qs`` ``(N, n)``; with an orientation
    target the norm of ``(distance, weight x angle)``, the residual the local steps minimise."""
    placements = robot.fk_batch_transforms(np.atleast_2d(qs))
    errors = np.linalg.norm(placements[:, :3, 3] - np.asarray(target)[None], axis=1)
    if rotation is not None and weight > 0:
        trace = np.einsum("ij,nij->n", rotation, placements[:, :3, :3])
        errors = np.hypot(errors, weight * np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))
    return errors


def tool_error(robot, q: np.ndarray, target, rotation=None, weight: float = 0.0) -> float:
    return float(tool_errors(robot, q[None], target, rotation, weight)[0])


def local_refine(robot, q0, target, rotation=None, weight: float = 0.0,
                 iterations: int = LOCAL_ITERATIONS) -> tuple[np.ndarray, float]:
    """The best answer near ``q0``: damped least-squares steps inside the limits, each moving a joint
    at most ``LOCAL_TRUST`` of its range, a step kept only if it lowers the error (:func:`tool_errors`).
    ``(q, error [m])``."""
    import pinocchio as pin

    span = np.maximum(robot.upper - robot.lower, 1e-12)
    q = robot.clamp(np.asarray(q0, dtype=float))
    target = np.asarray(target, dtype=float)
    use_rot = rotation is not None and weight > 0

    def measure(q):
        """The residual the steps minimise and :func:`tool_errors`' error, from one Pinocchio FK (a
        fifth of the batch path's time for one q: this loop is most of a 500 Hz tick's controller time)."""
        placement = robot.fk(q)
        r = target - placement[:3, 3]
        err = float(np.sqrt(r @ r))
        if use_rot:
            trace = float(np.sum(rotation * placement[:3, :3]))
            err = float(np.hypot(err, weight * np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))))
            r = np.concatenate([r, weight * pin.log3(rotation @ placement[:3, :3].T)])
        return r, err

    r, err = measure(q)
    eye = np.eye(robot.n)
    for _ in range(iterations):
        jac = robot.jacobian(q)
        jac = np.vstack([jac[:3], weight * jac[3:]]) if use_rot else jac[:3]
        jac_u = jac * span  # joints scaled by their range, so revolute and prismatic compare alike
        lam = LOCAL_DAMPING * max(float(np.sum(jac_u * jac_u)), 1e-12)
        du = np.linalg.solve(jac_u.T @ jac_u + lam * eye, jac_u.T @ r)
        du *= min(1.0, LOCAL_TRUST / max(float(np.max(np.abs(du))), 1e-300))
        q_new = robot.clamp(q + du * span)
        r_new, err_new = measure(q_new)
        if not err_new < err:
            break
        q, err, r = q_new, err_new, r_new
    # the answer's error as the callers compare it with the solver's (tool_error, the batch FK)
    return q, tool_error(robot, q, target, rotation, weight)
