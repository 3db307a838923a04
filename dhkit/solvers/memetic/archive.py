"""Stage 2a, the archive: for every cell of the workspace box, the optima of distinct basins.

Built once per solver (0.3-0.7 s) from a seeded sample of the joint box, half of it with joints on
their limits (the closest points of unreachable targets lie there): for each centre of a ``grid``^3
grid over the workspace box, the nearest samples of up to ``neighbours`` distinct basins, each refined
towards that centre (vectorised LM, :func:`lm_many`), stored with their tool points, Jacobians and
joint axes, so that reading them costs no FK. A cold start begins at the optimum nearest to its
target; the evidence check refines those of the target's cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dhkit.solvers.base import SolveRequest
from dhkit.solvers.memetic.kinematics import Kinematics

NEAREST = 48  # samples looked at per centre when picking its distinct basins
DISTINCT = 0.15  # two samples are of distinct basins when apart by this much of a joint's range
REFINE_STEPS = 25


@dataclass(frozen=True)
class Archive:
    """Per cell between the centres of a ``grid``^3 grid: the ``8 K`` optima of its 8 corner centres,
    ``optima`` ``((grid - 1)^3, 8 K, n)``, their tool points ``(.., 8 K, 3)``, position Jacobians
    ``(.., 8 K, 3, n)`` and joint axes ``(.., 8 K, n, 3)`` (world frame, zero for a slide). Read-only."""

    optima: np.ndarray
    points: np.ndarray
    jacobians: np.ndarray
    axes: np.ndarray
    grid: int
    rotations: np.ndarray | None = None  # (cells, 8 K, 3, 3) tool orientations of the optima (float32)

    def cell(self, workspace, target: np.ndarray):
        """``(q (8 K, n), points (8 K, 3), J (8 K, 3, n), axes (8 K, n, 3))`` of the cell around ``target``."""
        g = self.grid
        cell = np.floor((target - workspace.lower) / np.maximum(workspace.extent, 1e-12) * (g - 1))
        i, j, k = (min(max(int(c), 0), g - 2) for c in cell)
        index = (i * (g - 1) + j) * (g - 1) + k
        return self.optima[index], self.points[index], self.jacobians[index], self.axes[index]

    def pose_cell(self, workspace, target: np.ndarray):
        """``(q (8 K, n), points (8 K, 3), rotations (8 K, 3, 3))`` of the cell around ``target``, as
        writable C arrays of float64 (what the compiled pose start reads)."""
        g = self.grid
        cell = np.floor((target - workspace.lower) / np.maximum(workspace.extent, 1e-12) * (g - 1))
        i, j, k = (min(max(int(c), 0), g - 2) for c in cell)
        index = (i * (g - 1) + j) * (g - 1) + k
        return self._writable[0][index], self._writable[1][index], self._writable[2][index]

    @cached_property
    def _writable(self):
        return (np.array(self.optima), np.array(self.points), np.array(self.rotations, dtype=np.float64))

    def nearest(self, workspace, target: np.ndarray) -> tuple[np.ndarray, float]:
        """The optimum of the cell whose tool point is nearest to ``target``, and that distance [m]."""
        q, points, _, _ = self.cell(workspace, target)
        d = points - target
        d2 = np.einsum("bi,bi->b", d, d)
        i = int(np.argmin(d2))
        return q[i], float(np.sqrt(d2[i]))


def empty_cell(n: int):
    return np.empty((0, n)), np.empty((0, 3)), np.empty((0, 3, n)), np.empty((0, n, 3))


def build(kin: Kinematics, size: int, seed: int, grid: int, neighbours: int, damping: float) -> Archive:
    """The archive of ``size`` seeded samples, ``neighbours`` basins per centre of a ``grid``^3 grid."""
    robot = kin.robot
    rng = np.random.default_rng(seed)
    count = max(size, 1)
    q = rng.uniform(robot.lower, robot.upper, size=(count, robot.n))
    snap = (rng.random(q.shape) < 0.3) & (np.arange(count) % 2 == 0)[:, None]
    q = np.where(snap, np.where(rng.random(q.shape) < 0.5, robot.lower, robot.upper), q)
    p = robot.fk_batch(q)
    ws = robot.workspace
    g, k = grid, neighbours
    axes = [np.linspace(lo, hi, g) for lo, hi in zip(ws.lower, ws.upper, strict=True)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    near = min(NEAREST, count)
    d2 = (centres ** 2).sum(axis=1)[:, None] - 2.0 * centres @ p.T + (p ** 2).sum(axis=1)[None, :]
    nearest = np.argpartition(d2, near - 1, axis=1)[:, :near]
    nearest = np.take_along_axis(nearest, np.argsort(np.take_along_axis(d2, nearest, 1), axis=1), 1)
    starts = np.empty((len(centres), k, robot.n))
    scaled = q / kin.span
    for c, row in enumerate(nearest):  # greedy: the nearest sample of each distinct basin
        chosen = [row[0]]
        for i in row[1:]:
            if len(chosen) == k:
                break
            if all(np.abs(scaled[i] - scaled[j]).max() > DISTINCT for j in chosen):
                chosen.append(i)
        chosen += [chosen[0]] * (k - len(chosen))
        starts[c] = q[chosen]
    flat = lm_many(kin, starts.reshape(-1, robot.n), np.repeat(centres, k, axis=0), REFINE_STEPS, damping)
    minus_points, jac, joint_axes = kin.rows(flat, SolveRequest(np.zeros(3), flat[0], np.inf), True)
    # rows of each cell between centres: those of its 8 corner centres
    base = np.stack(np.meshgrid(*(3 * [np.arange(g - 1)]), indexing="ij"), axis=-1).reshape(-1, 3)
    corners = ((base[:, 0] * g + base[:, 1]) * g + base[:, 2])[:, None] + np.array(
        [(i * g + j) * g + m for i in (0, 1) for j in (0, 1) for m in (0, 1)])[None, :]
    rows = (corners[:, :, None] * k + np.arange(k)).reshape(len(base), 8 * k)
    arrays = [np.ascontiguousarray(a[rows]) for a in (flat, -minus_points, jac, joint_axes)]
    for a in arrays:  # solves read views of these: never write through one
        a.setflags(write=False)
    rotations = np.ascontiguousarray(robot.fk_batch_transforms(flat)[:, :3, :3].astype(np.float32)[rows])
    rotations.setflags(write=False)
    return Archive(*arrays, g, rotations)


def lm_many(kin: Kinematics, qs: np.ndarray, targets: np.ndarray, steps: int, damping: float) -> np.ndarray:
    """Vectorised bounded LM on rows ``qs`` ``(B, n)``, row ``b`` towards ``targets[b]`` (positions),
    with ``robot.position_jacobian_batch``: thousands of rows share each numpy call."""
    robot = kin.robot
    lower, upper, span = robot.lower, robot.upper, kin.span
    qs = np.clip(qs, lower, upper)
    mu = np.full(len(qs), damping)
    p, jac = robot.position_jacobian_batch(qs)
    r = targets - p
    err = np.linalg.norm(r, axis=1)
    eye = np.eye(3)
    for _ in range(steps):
        ju = jac * span
        g = np.einsum("bmn,bm->bn", ju, r)
        blocked = ((qs <= lower) & (g < 0)) | ((qs >= upper) & (g > 0))
        jf = ju * ~blocked[:, None, :]
        jjt = jf @ np.transpose(jf, (0, 2, 1))
        scale = np.trace(jjt, axis1=1, axis2=2) / 3.0 + 1e-12
        y = np.linalg.solve(jjt + (mu * scale)[:, None, None] * eye, r[..., None])[..., 0]
        trial = np.clip(qs + np.einsum("bmn,bm->bn", jf, y) * span, lower, upper)
        p_t, jac_t = robot.position_jacobian_batch(trial)
        r_t = targets - p_t
        err_t = np.linalg.norm(r_t, axis=1)
        better = err_t < err
        qs[better], r[better] = trial[better], r_t[better]
        jac[better], err[better] = jac_t[better], err_t[better]
        mu = np.where(better, np.maximum(mu / 3.0, 1e-9), mu * 4.0)
    return qs
