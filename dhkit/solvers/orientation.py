"""Which tool rotations an arm can serve (from its Jacobian), and a pose solve that serves only those.

An arm with fewer than six joints cannot turn its tool about every axis: a 4-DOF knuckle boom crane
turns it about the vertical (its slew) and about one horizontal axis (its booms), and holding a tool
position it keeps a single rotation free (the booms' redundancy). Asked for a full orientation, a solver
that weighs orientation against position then gives up metres of position for an orientation it can
never reach. :func:`serve_pose` solves the position first and then serves, in the position's null
space, the part of the orientation the arm can turn while holding it (task priority), and
:func:`served_rotations` says which part that is.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

RANK_TOL = 1e-6  # singular values below this times the largest count as zero
SERVE_STEPS = 60  # null-space iterations of the orientation refinement
AXIS_NAMES = {0: "roll (about x)", 1: "pitch (about y)", 2: "yaw (about z)"}


@dataclass(frozen=True)
class ServedRotations:
    """``turn``: unit axes ``(k, 3)`` (world) the tool can turn about at all; ``holding``: ``(h, 3)`` those it
    can turn about while its position holds (``h = 3`` for a full 6-DOF arm away from singularities)."""

    turn: np.ndarray
    holding: np.ndarray

    @property
    def full(self) -> bool:
        return len(self.holding) >= 3

    def describe(self) -> str:
        """One sentence: how many rotations, and about which axes."""
        if self.full:
            return "this arm serves every orientation while holding the position"
        turn = ", ".join(axis_text(a) for a in self.turn) or "none"
        hold = ", ".join(axis_text(a) for a in self.holding) or "none"
        return (f"this arm turns its tool about {len(self.turn)} of 3 axes ({turn}); holding the position, about "
                f"{len(self.holding)} ({hold}): it cannot control the rest of the orientation")

    def to_json(self) -> dict:
        return {"turn_axes": self.turn.tolist(), "holding_axes": self.holding.tolist(),
                "turn": [axis_text(a) for a in self.turn], "holding": [axis_text(a) for a in self.holding]}


def axis_text(axis: np.ndarray) -> str:
    """``yaw (about z)`` for an axis along a world axis (within 1 deg), else ``about [x, y, z]``."""
    a = np.asarray(axis, dtype=float)
    k = int(np.argmax(np.abs(a)))
    if abs(a[k]) > np.cos(np.radians(1.0)):
        return AXIS_NAMES[k]
    where = "the horizontal axis " if abs(a[2]) < np.sin(np.radians(1.0)) else ""
    return f"about {where}[" + ", ".join(f"{v + 0.0:.3f}" for v in np.round(a * np.sign(a[k]), 3)) + "]"


def _basis(matrix: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``(r, rows)`` of the column space of ``matrix``."""
    if matrix.size == 0:
        return np.zeros((0, matrix.shape[0]))
    u, s, _ = np.linalg.svd(matrix, full_matrices=False)
    if s.size == 0 or s[0] <= 0:
        return np.zeros((0, matrix.shape[0]))
    return u[:, s > RANK_TOL * s[0]].T


def _null_space(jp: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``(n, k)`` of the joint motions that leave the tool position where it is."""
    _, s, vt = np.linalg.svd(jp)
    rank = int(np.sum(s > RANK_TOL * max(s[0], 1e-12))) if s.size else 0
    return vt[rank:].T


def served_rotations(robot, q) -> ServedRotations:
    """The rotations the tool can make at joints ``q`` (SI), from the tool Jacobian ``(6, n)``: the angular
    rows' column space (``turn``) and its part reachable in the position's null space (``holding``)."""
    jac = robot.jacobian(q)
    jp, jw = jac[:3], jac[3:]
    return ServedRotations(turn=_basis(jw), holding=_basis(jw @ _null_space(jp)))


def _rotation_error(robot, q, rotation) -> tuple[np.ndarray, np.ndarray]:
    """``(position (3,), world rotation vector (3,) from the tool's orientation to ``rotation``)``."""
    import pinocchio as pin

    t = robot.fk(q)
    return t[:3, 3], np.asarray(pin.log3(rotation @ t[:3, :3].T))


def _hold_position(robot, q, target, steps: int = 4) -> np.ndarray:
    """``q`` moved back onto ``target`` by a few Gauss-Newton steps of the position alone (joints clamped)."""
    for _ in range(steps):
        e_p = target - robot.fk(q)[:3, 3]
        if np.linalg.norm(e_p) < 1e-9:
            break
        q = robot.clamp(q + np.linalg.lstsq(robot.jacobian(q)[:3], e_p, rcond=None)[0])
    return q


def serve_pose(solver, target, rotation, *, time_limit: float | None = None):
    """Position first, then the servable part of the orientation ``rotation (3, 3)``: ``(IKResult, served)``.

    The position comes from ``solver.position(target)`` (no orientation: nothing traded against it); then
    damped steps in that position's null space turn the tool towards ``rotation`` as far as the arm's
    redundancy lets it (the position held by a first-priority correction, joints clamped to their limits).
    The refined answer is kept only if its position error stays within the tolerance of the first one and
    it enters no keep-out zone; ``orientation_error`` [rad] is then the whole remaining angle (what the
    arm cannot serve). ``served`` is :class:`ServedRotations` at the answer.
    """
    robot = solver.robot
    first = solver.position(target, time_limit=time_limit)
    target = np.asarray(target, dtype=float)
    q = np.array(first.q, dtype=float)
    best_q, best_angle = q.copy(), float(np.linalg.norm(_rotation_error(robot, q, rotation)[1]))
    for _ in range(SERVE_STEPS):
        jac = robot.jacobian(q)
        jp, jw = jac[:3], jac[3:]
        p, e_w = _rotation_error(robot, q, rotation)
        e_p = target - p
        dq_p = np.linalg.lstsq(jp, e_p, rcond=None)[0]
        null = _null_space(jp)
        if null.shape[1] == 0:
            break
        jn = jw @ null
        damping = 1e-4
        z = np.linalg.solve(jn.T @ jn + damping * np.eye(jn.shape[1]), jn.T @ (e_w - jw @ dq_p))
        step = dq_p + null @ z
        if not np.all(np.isfinite(step)) or np.linalg.norm(step) < 1e-10:
            break
        # scaled as a whole (a clipped component would turn the step out of the null space): at most a tenth
        # of any joint's range per iteration
        room = 0.1 * (robot.upper - robot.lower)
        step = step * min(1.0, float(np.min(room / np.maximum(np.abs(step), 1e-12))))
        for _ in range(8):  # a shorter step where the full one costs position (curvature, a limit)
            q_new = _hold_position(robot, robot.clamp(q + step), target)
            p_new, e_new = _rotation_error(robot, q_new, rotation)
            if (np.linalg.norm(target - p_new) <= first.error + 0.5 * first.tolerance
                    and np.linalg.norm(e_new) < best_angle - 1e-9):
                break
            step = 0.5 * step
        else:
            break  # no shorter step turns the tool further without costing position: as far as it goes
        q = q_new
        best_q, best_angle = q.copy(), float(np.linalg.norm(e_new))
    if solver.zone_check and solver.zone_check.depth(best_q) > 0.0:
        best_q = np.array(first.q, dtype=float)
    position = robot.fk(best_q)[:3, 3]
    error = float(np.linalg.norm(np.asarray(target, dtype=float) - position))
    _, e_w = _rotation_error(robot, best_q, rotation)
    best_q.setflags(write=False)
    check = solver.zone_check
    zones_hit = check.hits(best_q) if check else check.report(best_q)
    result = replace(first, q=best_q, position=position, error=error, zones_hit=zones_hit,
                     success=bool(error <= first.tolerance and not (zones_hit and check) and (
                         solver.orientation_tolerance is None
                         or float(np.linalg.norm(e_w)) <= solver.orientation_tolerance)),
                     orientation_error=float(np.linalg.norm(e_w)))
    return result, served_rotations(robot, best_q)


def best_pose_answer(solver, target, rotation, result):
    """``(result, served, position_first)``: the better of the solver's pose answer ``result`` and
    :func:`serve_pose`'s (position first, then the servable orientation), for an arm that cannot serve
    every rotation while holding a position; a full arm keeps ``result``.

    Better means the position within the tolerance first, then the smaller orientation error.
    """
    served = served_rotations(solver.robot, result.q)
    if served.full:
        return result, served, False
    alt, served_alt = serve_pose(solver, target, rotation)

    def key(res):
        missed = res.error > res.tolerance
        return (missed, res.error if missed else res.orientation_error)

    if key(alt) < key(result):
        return alt, served_alt, True
    return result, served, False
