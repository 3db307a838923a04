"""The memetic solver's kinematics: residuals and Jacobians of the least-squares problem it solves.

The residual of a configuration ``q`` is ``r = (x_t - p(q), w log(R_t R(q)^T))`` (the orientation part
only when the request has a rotation, weighted ``w`` [m/rad]); ``J = -dr/dq``. Pinocchio per
configuration (``computeFrameJacobian``, ~2 us) serves the fast path and the handful of rows the
evidence check and the elites refine; ``robot.fk_batch`` serves whole populations.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from dhkit.solvers.base import SolveRequest, weigh

_LEVI_CIVITA = np.zeros((3, 3, 3))  # eps[i, j, k]: (a x b)_i = eps[i, j, k] a_j b_k; read-only
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI_CIVITA[_i, _j, _k], _LEVI_CIVITA[_i, _k, _j] = 1.0, -1.0
_LEVI_CIVITA.setflags(write=False)
PIN_BATCH = 8  # below this many configurations, Pinocchio per config beats the numpy batch FK


def log3_batch(rotation_error: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(N, 3)`` [rad] of rotations ``(N, 3, 3)`` (world frame error ``R_t R^T``)."""
    r = rotation_error
    cos = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    vee = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    sin = np.sin(angle)
    # near 0 the ratio angle/sin -> 1; near pi the vee vanishes: any axis is a fair descent direction
    factor = np.where(sin > 1e-9, angle / np.maximum(2.0 * sin, 1e-12), 0.5)
    out = vee * factor[:, None]
    near_pi = (sin <= 1e-9) & (angle > 1.0)
    if np.any(near_pi):
        diag = np.diagonal(r[near_pi], axis1=1, axis2=2)
        axis = np.sqrt(np.maximum((diag + 1.0) / 2.0, 0.0))
        out[near_pi] = axis * np.pi
    return out


class Kinematics:
    """What every stage shares: the robot, its scaled joints and the solver's two small thresholds.

    ``span`` ``(n,)``: joint ranges (a step is taken in scaled joints ``u = (q - lower) / span``);
    ``ftol`` [m]: an accepted step that gains less is no progress; ``goal`` [m]: a bit inside the
    tolerance, so that FK noise never flips ``success``; ``orientation_goal`` [rad] likewise for a
    pose target's orientation, or None (then only the position is asked to be within ``goal``).
    """

    def __init__(self, robot, tolerance: float, orientation_tolerance: float | None = None):
        self.robot = robot
        self.span = np.maximum(robot.upper - robot.lower, 1e-12)
        self.ftol = 1e-3 * tolerance
        self.goal = 0.25 * tolerance
        self.orientation_goal = None if orientation_tolerance is None else 0.25 * orientation_tolerance
        self.eye = np.eye(robot.n)
        self.outer = np.outer(self.span, self.span)
        self.revolute_mask = robot.revolute.astype(float)
        self.upper_mask = np.triu(np.ones((robot.n, robot.n), dtype=bool))

    @cached_property
    def pinocchio(self):
        import pinocchio as pin

        model = self.robot.to_pinocchio()
        return pin, model, model.createData(), model.getFrameId("tool")

    # ---- done? ---------------------------------------------------------------------------------------
    def reached(self, r: np.ndarray, request: SolveRequest) -> bool:
        """True when residual ``r`` ``(m,)`` meets the goal: position, and orientation if asked."""
        if request.rotation is None or self.orientation_goal is None:
            return float(np.sqrt(r @ r)) <= self.goal
        position = float(np.sqrt(r[:3] @ r[:3]))
        angle = float(np.sqrt(r[3:] @ r[3:])) / max(request.orientation_weight, 1e-300)
        return position <= self.goal and angle <= self.orientation_goal

    def reached_rows(self, r: np.ndarray, request: SolveRequest) -> np.ndarray:
        """:meth:`reached` for rows ``r`` ``(B, m)``."""
        if request.rotation is None or self.orientation_goal is None:
            return np.sqrt(np.einsum("bi,bi->b", r, r)) <= self.goal
        position = np.sqrt(np.einsum("bi,bi->b", r[:, :3], r[:, :3]))
        angle = np.sqrt(np.einsum("bi,bi->b", r[:, 3:], r[:, 3:])) / max(request.orientation_weight, 1e-300)
        return (position <= self.goal) & (angle <= self.orientation_goal)

    # ---- populations (numpy batch FK) ------------------------------------------------------------------
    def residual(self, qs: np.ndarray, request: SolveRequest) -> np.ndarray:
        """Residuals ``(N, 3)`` or ``(N, 6)`` of rows ``qs`` ``(N, n)``."""
        robot, rot = self.robot, request.rotation
        if len(qs) < PIN_BATCH:  # Pinocchio per configuration beats the numpy batch on a few rows
            placements = np.stack([robot.fk(q) for q in qs]) if len(qs) else np.empty((0, 4, 4))
        elif rot is None:
            return weigh(request, request.target[None, :] - robot.fk_batch(qs))
        else:
            placements = robot.fk_batch_transforms(qs)
        r = weigh(request, request.target[None, :] - placements[:, :3, 3])
        if rot is None:
            return r
        rotation_error = rot[None] @ np.transpose(placements[:, :3, :3], (0, 2, 1))
        return np.concatenate([r, request.orientation_weight * log3_batch(rotation_error)], axis=1)

    def cost(self, qs: np.ndarray, request: SolveRequest) -> np.ndarray:
        return np.linalg.norm(self.residual(qs, request), axis=1)

    # ---- a few rows (Pinocchio per configuration) -------------------------------------------------------
    def rows(self, qs: np.ndarray, request: SolveRequest, axes: bool):
        """Per row: residual ``r`` ``(B, m)``, ``J = -dr/dq`` ``(B, m, n)`` and, if asked, the joints'
        rotation axes in the world ``(B, n, 3)`` (zero for a slide)."""
        pin, model, data, tool = self.pinocchio
        count = len(qs)
        rot = request.rotation
        j6 = np.empty((count, 6, self.robot.n))
        points = np.empty((count, 3))
        rotations = np.empty((count, 3, 3)) if rot is not None else None
        jacobian = pin.computeFrameJacobian
        frame = pin.LOCAL_WORLD_ALIGNED
        for b, q in enumerate(qs):  # the loop does only what must be per row: numpy works on the batch
            j6[b] = jacobian(model, data, q, tool, frame)
            placement = data.oMf[tool]
            points[b] = placement.translation
            if rot is not None:
                rotations[b] = placement.rotation
        r = request.target - points
        jp = j6[:, :3]
        if request.weights is not None:
            r, jp = r * request.weights, jp * request.weights[:, None]
        omega = np.transpose(j6[:, 3:] * self.revolute_mask, (0, 2, 1)) if axes else None
        if rot is None:
            return r, jp, omega
        w = request.orientation_weight
        log = log3_batch(rot[None] @ np.transpose(rotations, (0, 2, 1)))
        return np.concatenate([r, w * log], axis=1), np.concatenate([jp, w * j6[:, 3:]], axis=1), omega

    def one(self, q: np.ndarray, request: SolveRequest) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residual ``(m,)``, ``J = -dr/dq`` ``(m, n)``, angular Jacobian ``(3, n)`` of one configuration."""
        pin, model, data, tool = self.pinocchio
        j6 = pin.computeFrameJacobian(model, data, q, tool, pin.LOCAL_WORLD_ALIGNED)
        placement = data.oMf[tool]
        r = request.target - placement.translation
        jp = j6[:3]
        if request.weights is not None:
            r, jp = r * request.weights, jp * request.weights[:, None]
        omega = j6[3:]  # the joint axes are its revolute columns: see curvature_one
        if request.rotation is None:
            return r, jp, omega
        w = request.orientation_weight
        return np.concatenate([r, w * pin.log3(request.rotation @ placement.rotation.T)]), \
            np.concatenate([jp, w * j6[3:]]), omega

    # ---- second order (position targets) ----------------------------------------------------------------
    def curvature(self, r: np.ndarray, jac: np.ndarray, omega: np.ndarray, weights=None) -> np.ndarray:
        """``sum_k r_k d2p_k/dq2`` ``(B, n, n)`` for residuals ``r`` ``(B, >=3)``.

        ``d2p/dqi dqj = w_a x J_b`` with ``a = min(i, j)``, ``b = max(i, j)`` (``w`` = the joint's rotation
        axis, zero for a slide), so ``r . d2p/dqi dqj = (r x w_a) . J_b``: one cross and one product.
        With per-axis ``weights`` W (``r = W e``, ``J = W J_p``) the term of ``|W e|^2 / 2`` is
        ``(W r) . d2p = ((W r) x w_a) . (J_b / W)``.
        """
        if weights is not None:
            r, jac = r[:, :3] * weights, jac[:, :3] / weights[:, None]
        c = np.einsum("ijk,bj,bak->bai", _LEVI_CIVITA, r[:, :3], omega)  # c[b, a] = r_b x w_a
        m = c @ jac[:, :3, :]  # m[a, b] = (r x w_a) . J_b
        return np.where(self.upper_mask, m, np.transpose(m, (0, 2, 1)))

    def curvature_one(self, r: np.ndarray, jac: np.ndarray, angular: np.ndarray, weights=None) -> np.ndarray:
        """:meth:`curvature` of one configuration ``(n, n)``, from its angular Jacobian ``(3, n)``."""
        if weights is not None:
            r, jac = r[:3] * weights, jac[:3] / weights[:, None]
        skew = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])  # skew @ w = r x w
        m = (skew @ (angular * self.revolute_mask)).T @ jac[:3]  # m[a, b] = (r x w_a) . J_b
        return np.where(self.upper_mask, m, m.T)

    def apart(self, pool: np.ndarray, q: np.ndarray, jac: np.ndarray) -> np.ndarray:
        """Rows of ``pool`` in another basin than ``q``: apart in the joints that move the tool at ``q``
        (a wrist roll on the tool axis does not)."""
        scale = self.robot.workspace.scale
        moves_tool = np.linalg.norm(jac[:3], axis=0) * self.span > 1e-6 * scale
        return (np.abs(pool - q) / self.span * moves_tool).max(axis=1) > 0.05
