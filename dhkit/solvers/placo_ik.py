"""Placo's QP-based ``KinematicsSolver`` as a baseline mapping solver.

The arm is loaded from the URDF that :meth:`Robot.to_urdf` derives from the D-H table. Placo always
adds a floating base to a robot: it is masked so that only the arm's joints move. Joint limits are
hard constraints of each QP step; the tool point is a soft position task; Placo's regularisation task
(a penalty ``mu |dq|^2`` on the step) keeps the steps bounded where the position task is singular or
unreachable, where Placo otherwise oscillates.

One ``solve`` is one linearised step, so the step is iterated to convergence. A fixed ``mu`` is either
too weak (steps overshoot and oscillate on unreachable targets, and a stop rule sees no progress) or
too strong (a crawl: on the crane the telescope's metres are penalised like the slew's radians, and a
fixed 1e-2 left targets metres short after 300 steps), so ``mu`` is adapted the Levenberg-Marquardt
way: a step that lowers the error is kept and ``mu`` shrinks, a step that does not is undone (the best
iterate is reloaded into Placo's robot state) and ``mu`` grows. The iteration stops when the error is negligible,
when ``patience`` kept steps in a row each gain less than ``stall``, or when ``mu`` exceeds
:data:`MU_MAX` (no step of any size lowers the error: a stationary point, often on a joint limit).

This is a *local* method: what it cannot do is leave the basin it starts in. On the benchmark grid
most of its misses are unreachable targets where it converges, verifiably (a bounded LM polish from
its answer gains nothing), to a local minimum: the other arm branch, or a joint limit in the way.
A warm start carries such a branch along a path. ``restarts`` adds starts: the robot's home first
(what a cold start would do), then uniform random ones.
"""

from __future__ import annotations

import math

import numpy as np

from dhkit.errors import InvalidParameterError, MissingDependencyError
from dhkit.solvers.base import MAX_COUNT, Solver, SolveRequest, bounded, check_parameters, weigh
from dhkit.solvers.zones import clear_first

MU_MIN = 1e-6  # lower bound of the adaptive regularisation weight: keeps each QP strictly convex
MU_MAX = 1e4  # above this no step lowers the error: the iterate is stationary
MU_DOWN = 3.0  # mu /= MU_DOWN after a kept step (the Marquardt factors: quick to trust, quicker to doubt)
MU_UP = 4.0  # mu *= MU_UP after an undone step


class PlacoSolver(Solver):
    """Placo ``KinematicsSolver`` iterated to convergence (position task on ``tool``, limits on).

    Parameters (beyond the common ones): ``regularization`` (1e-2), the starting weight of Placo's
    regularisation task relative to the position task, whose errors are normalised by the workspace
    diagonal so the weight means the same on a 1.7 m arm and a 134 m crane; it then adapts within
    [:data:`MU_MIN`, :data:`MU_MAX`]. ``max_iterations`` (300) QP steps per start; ``stall`` [m]
    (``tolerance / 10_000``) and ``patience`` (5): converged once ``patience`` kept steps in a row
    each lower the error by less than ``stall``; ``restarts`` (0: the plain baseline): extra starts
    when the first one ends outside the tolerance, within the time limit: the robot's home (unless
    it was the seed), then uniform random ones from the seeded RNG.
    """

    name = "placo"

    def __init__(self, robot, *, regularization: float = 1e-2, max_iterations: int = 300,
                 stall: float | None = None, patience: int = 5, restarts: int = 0, **common):
        super().__init__(robot, **common)
        if not MU_MIN <= regularization <= MU_MAX:
            raise InvalidParameterError(f"{self.name}: regularization must be in [{MU_MIN:g}, {MU_MAX:g}], "
                                        f"got {regularization}")
        check_parameters(self.name, [
            bounded("max_iterations", max_iterations, 1, MAX_COUNT),
            bounded("patience", patience, 1, MAX_COUNT),
            bounded("restarts", restarts, 0, MAX_COUNT),
        ])
        if stall is not None and not stall >= 0:
            raise InvalidParameterError(f"placo: stall must be >= 0 m, got {stall}")
        try:
            import placo
        except ImportError as exc:  # pragma: no cover - placo is a core dependency
            raise MissingDependencyError("the 'placo' solver needs Placo: pip install 'placo==0.10.2' "
                                         "'pin==3.8.0'") from exc
        self.regularization = float(regularization)
        self.max_iterations = int(max_iterations)
        self.stall = float(stall) if stall is not None else self.tolerance / 10_000.0
        self.patience = int(patience)
        self.restarts = int(restarts)
        self._scale = float(robot.workspace.scale)
        # RobotWrapper(path, flags, urdf_content): with content given the path is only a base for meshes.
        self._wrapper = placo.RobotWrapper("", 0, robot.to_urdf())
        self._offsets = np.array([self._wrapper.get_joint_offset(name) for name in robot.joint_names])
        self._ik = placo.KinematicsSolver(self._wrapper)
        self._ik.mask_fbase(True)
        self._ik.enable_joint_limits(True)
        self._position = self._ik.add_position_task("tool", np.zeros(3))
        self._axes = []  # with per-axis weights: one position task per axis, weighted w_i^2 (a weighted LSQ)
        if self._weights is None:
            self._position.configure("tool_position", "soft", 1.0 / self._scale**2)
        else:
            self._position.configure("tool_position", "soft", 0.0)
            for axis, w in zip("xyz", self._weights, strict=True):
                task = self._ik.add_position_task("tool", np.zeros(3))
                task.mask.set_axises(axis)  # the world axis (the position task's frame)
                task.configure(f"tool_position_{axis}", "soft", float(w) ** 2 / self._scale**2)
                self._axes.append(task)
        self._orientation = self._ik.add_orientation_task("tool", np.eye(3))
        self._orientation.configure("tool_orientation", "soft", 0.0)
        # In Placo 0.10 the argument (and set_weight) is the penalty's magnitude; the task's own
        # configure() weight multiplies it, so that one is left at 1.
        self._regularization = self._ik.add_regularization_task(self.regularization)
        self._qp_error = getattr(placo, "QPError", RuntimeError)

    def _set_q(self, q: np.ndarray) -> None:
        """Load ``q`` into Placo's robot state (the floating base stays at the origin)."""
        state = self._wrapper.state.q.copy()
        state[self._offsets] = q
        self._wrapper.state.q = state
        self._wrapper.update_kinematics()

    def _objective(self, request: SolveRequest) -> tuple[float, float]:
        """``(objective [m], position error [m])`` at Placo's current state; with per-axis weights the
        position error is the weighted one, ``|W e|``, which every stop rule then uses."""
        placement = self._wrapper.get_T_world_frame("tool")
        err = float(np.linalg.norm(weigh(request, request.target - placement[:3, 3])))
        if request.rotation is None:
            return err, err
        delta = request.rotation.T @ placement[:3, :3]
        angle = math.acos(min(1.0, max(-1.0, (np.trace(delta) - 1.0) / 2.0)))
        return math.hypot(err, request.orientation_weight * angle), err

    def _run(self, q0: np.ndarray, request: SolveRequest, trace: list | None = None
             ) -> tuple[np.ndarray, float, float, int, str]:
        """QP steps from ``q0`` to convergence: ``(best q, objective, position error, steps, reason)``.

        ``trace``, if given, receives ``(objective [m], |dq|, mu, kept)`` per step (for diagnosis).
        """
        self._set_q(q0)  # the warm start: Placo's state is the seed, not whatever the last call left
        best_q, (best, best_err) = q0.copy(), self._objective(request)
        mu, slow, steps = self.regularization, 0, 0
        zones = self.zone_check
        clear = not zones or zones.depth(q0) == 0.0  # once clear, every step is projected to stay clear
        while True:
            if request.rotation is None and best_err <= self.tolerance / 100.0:
                return best_q, best, best_err, steps, "converged"
            if steps >= self.max_iterations:
                return best_q, best, best_err, steps, "max_iterations"
            if request.clock() >= request.deadline:
                return best_q, best, best_err, steps, "time_limit"
            self._regularization.set_weight(mu)
            try:
                dq = self._ik.solve(True)  # True: apply the step to the wrapper's state
            except self._qp_error:  # an infeasible QP: keep the best iterate so far
                return best_q, best, best_err, steps, "stationary"
            self._wrapper.update_kinematics()
            steps += 1
            if zones:
                q_new = self._wrapper.state.q[self._offsets]
                if clear:  # the projection step: back along the QP step to a clear point (or refuse it)
                    q_back = zones.back_off(best_q, q_new)
                    if q_back is None:
                        self._set_q(best_q)
                        mu *= MU_UP
                        if mu > MU_MAX:
                            return best_q, best, best_err, steps, "stationary"
                        continue
                    if q_back is not q_new:
                        self._set_q(q_back)
                else:
                    clear = zones.depth(q_new) == 0.0
            value, err = self._objective(request)
            kept = math.isfinite(value) and value < best
            if trace is not None:
                trace.append((value, float(np.linalg.norm(dq)), mu, kept))
            if kept:
                slow = slow + 1 if best - value <= self.stall else 0
                best, best_err = value, err
                best_q = self._wrapper.state.q[self._offsets].copy()
                mu = max(mu / MU_DOWN, MU_MIN)
                if slow >= self.patience:
                    return best_q, best, best_err, steps, "stationary"
            else:  # undo the step and ask for a shorter one
                self._set_q(best_q)
                mu *= MU_UP
                if mu > MU_MAX:
                    return best_q, best, best_err, steps, "stationary"

    def _random_start(self) -> np.ndarray | None:
        """A uniform random start from the seeded RNG; with keep-out zones a clear one (None if none is found)."""
        if not self.zone_check:
            return self.rng.uniform(self.robot.lower, self.robot.upper)
        found = self.zone_check.clear_samples(self.rng, 1, self.robot.lower, self.robot.upper)
        return found[0] if len(found) else None

    def _configure(self, request: SolveRequest) -> None:
        self._position.target_world = request.target
        for task in self._axes:
            task.target_world = request.target
        if request.rotation is not None:
            self._orientation.R_world_frame = request.rotation
            self._orientation.configure("tool_orientation", "soft",
                                        (request.orientation_weight / self._scale) ** 2)
        else:
            self._orientation.configure("tool_orientation", "soft", 0.0)

    def _solve(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        """The plain solve; with keep-out zones, again with the projection step if its answer penetrates."""
        return clear_first(self, request, self._solve_once)

    def _solve_once(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        self._configure(request)
        q, best, err, steps, reason = self._run(request.q_seed, request)
        zones = self.zone_check
        inside = zones.depth(q) > 0.0 if zones else False  # a penetrating answer loses to any clear one
        if (reason == "converged" or err <= self.tolerance) and not inside:
            reason = "converged"
        # the first restart is the robot's home (what a cold start would do), unless that was the
        # seed; the others are uniform random
        home_first = not np.array_equal(request.q_seed, self.robot.clamp(self.robot.home))
        for k in range(self.restarts):
            if (err <= self.tolerance and not inside) or request.clock() >= request.deadline:
                break
            start = (self.robot.clamp(self.robot.home) if home_first and k == 0
                     else self._random_start())
            if start is None:  # the zones fill the joint box: no clear start to try
                break
            q_r, best_r, err_r, steps_r, _ = self._run(start, request)
            steps += steps_r
            r_in = zones.depth(q_r) > 0.0 if zones else False
            if (r_in, best_r) < (inside, best):
                q, best, err, inside = q_r, best_r, err_r, r_in
            reason = (f"{'converged' if err <= self.tolerance and not inside else 'stationary'}: "
                      f"after {k + 1} restarts")
        if request.clock() >= request.deadline and err > self.tolerance:
            reason = "time_limit"
        return q, steps, reason


class PlacoBestSolver(PlacoSolver):
    """``placo-best``: Placo in its best documented set-up, the baseline to beat.

    The set-up, and where it comes from:

    * the regularisation task: Placo's documentation ("Kinematics solver", *Regularization task*)
      recommends a regularisation task so that every QP is strictly convex and the steps stay bounded
      near singularities; here it starts at ``regularization`` = 1e-3 and adapts as in :class:`PlacoSolver`;
    * random restarts within the time budget: the TRAC-IK recipe (Beeson and Ames, "TRAC-IK: An
      open-source library for improved solving of generic inverse kinematics", Humanoids 2015), which
      restarts a local solver from uniform random configurations until the time limit; here up to
      ``restarts`` = 16, the robot's home first;
    * a patient stop rule (``patience`` = 3 kept steps with a gain below ``stall``) so that a restart
      is not wasted crawling in a basin that is already settled.

    Same parameters as :class:`PlacoSolver`, only other defaults; ``placo`` stays the plain baseline.
    """

    name = "placo-best"

    def __init__(self, robot, *, regularization: float = 1e-3, max_iterations: int = 300,
                 stall: float | None = None, patience: int = 3, restarts: int = 16, **common):
        super().__init__(robot, regularization=regularization, max_iterations=max_iterations, stall=stall,
                         patience=patience, restarts=restarts, **common)
