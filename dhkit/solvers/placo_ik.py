"""Placo's QP-based ``KinematicsSolver`` as a baseline mapping solver.

The arm is loaded from the URDF that :meth:`Robot.to_urdf` derives from the D-H table. Placo always
adds a floating base to a robot: it is masked so that only the arm's joints move. Joint limits are
hard constraints of each QP step; the tool point is a soft position task; a regularisation task
(a small penalty on the step) keeps the steps bounded where the position task is singular or
unreachable, where Placo otherwise oscillates. One ``solve`` is one linearised step, so the step is
repeated until the error stops improving; the best iterate is returned.
"""

from __future__ import annotations

import math
import time

import numpy as np

from dhkit.errors import InvalidParameterError, MissingDependencyError
from dhkit.solvers.base import Solver, SolveRequest


class PlacoSolver(Solver):
    """Placo ``KinematicsSolver`` iterated to convergence (position task on ``tool``, limits on).

    Parameters (beyond the common ones): ``regularization`` (1e-2), the weight of the step penalty
    relative to the position task, whose errors are normalised by the workspace diagonal so the
    weight means the same on a 1.7 m arm and a 134 m crane; ``max_iterations`` (300) QP steps per
    call; ``stall`` [m] (``tolerance / 1000``): converged once two steps in a row improve the best
    error by less; ``restarts`` (0: the plain baseline): extra uniform random starts when the first
    one ends outside the tolerance, within the time limit.
    """

    name = "placo"

    def __init__(self, robot, *, regularization: float = 1e-2, max_iterations: int = 300,
                 stall: float | None = None, restarts: int = 0, **common):
        super().__init__(robot, **common)
        if not regularization > 0:
            raise InvalidParameterError(f"placo: regularization must be > 0, got {regularization}")
        if max_iterations < 1 or restarts < 0:
            raise InvalidParameterError(f"placo: need max_iterations >= 1 and restarts >= 0; got "
                                        f"{max_iterations}, {restarts}")
        try:
            import placo
        except ImportError as exc:  # pragma: no cover - placo is a core dependency
            raise MissingDependencyError("the 'placo' solver needs Placo: pip install 'placo==0.10.2' "
                                         "'pin==3.8.0'") from exc
        self.regularization = float(regularization)
        self.max_iterations = int(max_iterations)
        self.stall = float(stall) if stall is not None else self.tolerance / 1000.0
        self.restarts = int(restarts)
        self._scale = float(robot.workspace.scale)
        # RobotWrapper(path, flags, urdf_content): with content given the path is only a base for meshes.
        self._wrapper = placo.RobotWrapper("", 0, robot.to_urdf())
        self._offsets = np.array([self._wrapper.get_joint_offset(name) for name in robot.joint_names])
        self._ik = placo.KinematicsSolver(self._wrapper)
        self._ik.mask_fbase(True)
        self._ik.enable_joint_limits(True)
        self._position = self._ik.add_position_task("tool", np.zeros(3))
        self._position.configure("tool_position", "soft", 1.0 / self._scale**2)
        self._orientation = self._ik.add_orientation_task("tool", np.eye(3))
        self._orientation.configure("tool_orientation", "soft", 0.0)
        self._regularization = self._ik.add_regularization_task(self.regularization)
        self._qp_error = getattr(placo, "QPError", RuntimeError)

    def _set_q(self, q: np.ndarray) -> None:
        state = self._wrapper.state.q.copy()
        state[self._offsets] = q
        self._wrapper.state.q = state
        self._wrapper.update_kinematics()

    def _objective(self, request: SolveRequest) -> tuple[float, float]:
        """``(objective [m], position error [m])`` at Placo's current state."""
        placement = self._wrapper.get_T_world_frame("tool")
        err = float(np.linalg.norm(request.target - placement[:3, 3]))
        if request.rotation is None:
            return err, err
        delta = request.rotation.T @ placement[:3, :3]
        angle = math.acos(min(1.0, max(-1.0, (np.trace(delta) - 1.0) / 2.0)))
        return math.hypot(err, request.orientation_weight * angle), err

    def _run(self, q0: np.ndarray, request: SolveRequest) -> tuple[np.ndarray, float, float, int]:
        """QP steps from ``q0`` until stationary: ``(best q, objective, position error, steps)``."""
        self._set_q(q0)
        best_q, (best, best_err) = q0.copy(), self._objective(request)
        slow, steps = 0, 0
        while steps < self.max_iterations and time.perf_counter() < request.deadline:
            if request.rotation is None and best_err <= self.tolerance / 100.0:
                break
            try:
                self._ik.solve(True)  # True: apply the step to the wrapper's state
            except self._qp_error:  # an infeasible QP: keep the best iterate so far
                break
            self._wrapper.update_kinematics()
            steps += 1
            value, err = self._objective(request)
            gain = best - value
            if value < best:
                best, best_err = value, err
                best_q = self._wrapper.state.q[self._offsets].copy()
            slow = slow + 1 if gain <= self.stall else 0
            if slow >= 2:
                break
        return best_q, best, best_err, steps

    def _solve(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        self._position.target_world = request.target
        if request.rotation is not None:
            self._orientation.R_world_frame = request.rotation
            self._orientation.configure("tool_orientation", "soft",
                                        (request.orientation_weight / self._scale) ** 2)
        else:
            self._orientation.configure("tool_orientation", "soft", 0.0)
        q, best, err, steps = self._run(request.q_seed, request)
        reason = "converged" if err <= self.tolerance else "stationary"
        for k in range(self.restarts):
            if err <= self.tolerance or time.perf_counter() >= request.deadline:
                break
            q_r, best_r, err_r, steps_r = self._run(
                self.rng.uniform(self.robot.lower, self.robot.upper), request)
            steps += steps_r
            if best_r < best:
                q, best, err = q_r, best_r, err_r
            reason = f"{'converged' if err <= self.tolerance else 'stationary'} after {k + 1} restarts"
        if time.perf_counter() >= request.deadline and err > self.tolerance:
            reason = "time limit"
        return q, steps, reason
