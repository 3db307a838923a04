"""The compiled fast path's pose pieces against their references: the allocation-free pose residual
against the general one, the in-place Cholesky against LAPACK, the archive cell found inside the
compiled call against :meth:`Archive.pose_cell` (the same answers bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.solvers.base import SolveRequest
from dhkit.solvers.memetic import POSE_STARTS, MemeticSolver
from dhkit.solvers.memetic import compiled as c
from dhkit.solvers.memetic import compiled_pose as cp


@pytest.fixture(scope="module")
def panda_solver():
    solver = MemeticSolver(dhkit.load_robot("panda"), tolerance=1e-5, orientation_tolerance=1e-5, zones=False)
    solver.prepare()
    return solver


def test_pose_residual_equals_the_general_one(panda_solver):
    robot, comp = panda_solver.robot, panda_solver._compiled
    rng = np.random.default_rng(5)
    n = robot.n
    for k in range(20):
        q, goal = rng.uniform(robot.lower, robot.upper, size=(2, n))
        rot = robot.fk(goal)[:3, :3]
        if k == 0:  # an orientation error of exactly pi (the axis from the diagonal)
            rot = robot.fk(q)[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        target, wts = rng.normal(size=3), np.array([1.0, 0.5, 0.25]) if k % 2 else np.ones(3)
        r_a, jac_a, jac6 = np.empty(6), np.empty((6, n)), np.empty((6, n))
        c._residual(comp.consts, comp.revolute, q, target, rot, 0.3, True, wts, r_a, jac6, jac_a)
        r_b, jac_b = np.empty(6), np.empty((6, n))
        cp._pose_residual(comp.consts, comp.revolute, q, target, rot, 0.3, wts, r_b, jac_b, np.empty((4, 4)),
                         np.empty((4, 4)), np.empty((n, 3)), np.empty((n, 3)))
        np.testing.assert_allclose(r_b, r_a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(jac_b, jac_a, rtol=0, atol=1e-12)


def test_cholesky_solve_equals_lapack_and_refuses_an_indefinite_matrix():
    rng = np.random.default_rng(2)
    for n in range(1, 8):
        a = rng.normal(size=(n + 3, n))
        a = a.T @ a + 1e-3 * np.eye(n)
        b = rng.normal(size=n)
        x = np.empty(n)
        assert cp._cholesky_solve(a.copy(), b, x)
        np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
    x = np.empty(2)
    assert not cp._cholesky_solve(np.array([[1.0, 2.0], [2.0, 1.0]]), np.ones(2), x)


def test_pose_solve_finds_the_cell_pose_cell_finds(panda_solver):
    solver = panda_solver
    robot, comp, arch = solver.robot, solver._compiled, solver._archive
    ws = robot.workspace
    rng = np.random.default_rng(9)
    qs = rng.uniform(robot.lower, robot.upper, size=(12, robot.n))
    poses = robot.fk_batch_transforms(qs)
    poses[:3, :3, 3] = ws.lower - 0.3 * ws.extent  # outside the box: the index is clamped to the border cells
    poses[3:5, :3, 3] = ws.upper + 0.2 * ws.extent
    mid = 0.5 * (robot.lower + robot.upper)
    for pose in poses:
        request = SolveRequest(pose[:3, 3].copy(), mid, np.inf, pose[:3, :3].copy(), 0.1 * ws.reach)
        a = comp.pose_starts(*arch.pose_cell(ws, request.target), mid, True, request, 30, 1e-3, POSE_STARTS)
        b = comp.pose_solve(arch, ws, mid, True, request, 30, 1e-3, POSE_STARTS)
        np.testing.assert_array_equal(b[0], a[0])
        assert tuple(b[1:]) == tuple(a[1:])
