"""Plug a custom mapping solver into dhkit: a Jacobian-transpose solver, used like the built-in ones.

A solver subclasses :class:`dhkit.solvers.Solver` and implements one method, ``_solve``; the base
class checks arguments, clamps to the joint limits, verifies the reached point by FK, sets the
honest ``success`` flag and builds the velocity mode (eq. 4) on top of it.

Use it directly, as below: ``make_solver(JacobianTransposeSolver, robot)``. To make it available by
name everywhere (``dhkit ik youbot 0.3 0 0.4 --solver jt``, ``dhkit bench --solver jt``), publish it
in a package whose ``pyproject.toml`` declares an entry point in the ``dhkit.solvers`` group::

    [project.entry-points."dhkit.solvers"]
    jt = "my_package.jt:JacobianTransposeSolver"

then ``pip install`` that package: ``dhkit.solvers.available_solvers()`` lists ``jt``.
"""

from __future__ import annotations

import numpy as np

import dhkit
from dhkit.solvers import Solver, SolveRequest, make_solver


class JacobianTransposeSolver(Solver):
    """Projected gradient descent on ``|x_t - p(q)|^2`` along ``J^T e`` with a backtracking step."""

    name = "jt"

    def __init__(self, robot, *, max_iterations: int = 500, **common):
        super().__init__(robot, **common)
        self.max_iterations = max_iterations

    def _solve(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        q = request.q_seed.copy()
        span = self.robot.upper - self.robot.lower  # scale each joint by its range: rad and m alike
        step = 0.1
        p, jac = self.robot.position_jacobian_batch(q[None])
        err = float(np.linalg.norm(request.target - p[0]))
        for it in range(self.max_iterations):
            if err <= self.tolerance / 10 or request.clock() > request.deadline:
                return q, it, "converged" if err <= self.tolerance / 10 else "time limit"
            grad = (jac[0].T @ (request.target - p[0])) * span
            trial = self.robot.clamp(q + step * span * grad / (np.linalg.norm(grad) + 1e-12))
            p_t, jac_t = self.robot.position_jacobian_batch(trial[None])
            err_t = float(np.linalg.norm(request.target - p_t[0]))
            if err_t < err:  # keep only improving steps: the error never rises
                q, p, jac, err, step = trial, p_t, jac_t, err_t, min(step * 1.5, 1.0)
            else:
                step *= 0.5
                if step < 1e-9:
                    return q, it, "stationary"
        return q, self.max_iterations, "max iterations"


def main() -> None:
    robot = dhkit.load_robot("youbot")
    solver = make_solver(JacobianTransposeSolver, robot, seed=0, time_limit=0.5)
    target = robot.position(robot.lower + 0.4 * (robot.upper - robot.lower))  # a reachable point
    result = solver.position(target)
    print(f"{solver.name}: target {np.round(target, 4)} m -> reached {np.round(result.position, 4)} m, "
          f"error {result.error * 1e3:.3f} mm, success {result.success}, {result.iterations} iterations "
          f"({result.reason}), q within limits: {robot.within_limits(result.q)}")
    # The velocity mode (eq. 4) comes for free from the base class.
    step = solver.velocity(result.q, [0.0, 0.0, 0.05], dt=0.01)
    print(f"velocity mode: qdot = {np.round(step.qdot, 3)} rad/s")
    # Built-in solvers come from the same factory, by name.
    reference = make_solver("dls", robot, seed=0).position(target)
    print(f"dls on the same target: error {reference.error * 1e3:.3f} mm")


if __name__ == "__main__":
    main()
