"""Damped least squares (Levenberg-Marquardt) with joint limits inside the iteration, and restarts.

The baseline the issue asks for, built so that it does not fail the way a clamped DLS does:

* **bounds inside the step**: joints sitting on a limit whose step would push them further out are
  frozen (their Jacobian column is removed and the step recomputed: an active set); the others are
  projected onto the box. A clamped DLS instead keeps proposing the same blocked step and stalls.
* **damping that grows with the error** (Sugihara's choice ``lambda = mu (|e|^2 + w_bar)`` in
  normalised units): a constant small damping takes huge steps on unreachable targets, where the
  residual never vanishes; ``mu`` adapts by Nielsen's rule (from how well the linear model
  predicted the gain) and a step is kept only if it lowers the cost, so the cost never rises.
* **stationarity detection**: a start ends when it reaches the target, stops improving, or can no
  longer find a descent step; an unreachable target then ends at its (local) closest point.
* **seeded restarts** where the first start stalls: starts from the stored FK samples whose tool
  points lie nearest the target, plus uniform random ones, until the target is reached, enough
  starts agree on the same best error (an unreachable target: the closest point is confirmed), or
  the deadline.

Units inside the iteration are normalised: positions by the workspace diagonal ``s`` [m], joints by
their range, so that a 1.7 m arm and a 134 m crane, and revolute and prismatic joints, look alike.
"""

from __future__ import annotations

import math

import numpy as np

from dhkit.solvers.base import MAX_COUNT, MAX_ROWS, Solver, SolveRequest, bounded, check_parameters
from dhkit.solvers.zones import clear_first

# The batched screening steps call a start stalled after accepted steps gaining less than this
# fraction of the cost; the single-start refinement uses the ``stall`` distance instead.
_STALL_GAIN = 1e-8


class DLSSolver(Solver):
    """Bounded damped least squares on the Pinocchio model, with active-set joint limits and restarts.

    Parameters (beyond the common ``tolerance``, ``time_limit``, ``seed``, ``orientation_weight``):

    * ``max_iterations``: LM iterations per start (100).
    * ``damping``: ``w_bar``, the damping floor in normalised units (1e-5); the damping is
      ``mu (|e_n|^2 + w_bar)`` with ``e_n`` the error over the workspace diagonal.
    * ``accuracy``: a start stops when its position error is below this [m] (default
      ``tolerance / 100``: Gauss-Newton converges quadratically there, so the last digits are cheap).
    * ``stall``: a start is stationary after two accepted steps each improving its error by less
      than this [m] (default ``tolerance / 1000``: 1 um for the 1 mm tolerance).
    * ``restarts``: at most this many extra starts per call (``None``: until the deadline).
    * ``pool``, ``screen_iterations``: a restart round screens ``pool`` starts (32; the first round
      all from the stored samples nearest the target, later rounds half of them and half uniform
      random) with ``screen_iterations`` LM steps (8), batched...
    * ``restart_batch``: ...then refines the best ``restart_batch`` of them (4) to stationarity.
    * ``confirm``: stop once this many starts end within ``agree`` [m] (default ``tolerance / 20``) of
      the best error found (3): the closest point of an unreachable target, found again and again.
    * ``samples``: FK samples stored for the nearest-sample restarts (4096, drawn once, seeded).
    * ``velocity_restarts``: restarts allowed in velocity mode (0): a step of a control loop should
      stay on its branch; a restart could jump to another one, which is no velocity at all.
    """

    name = "dls"

    def __init__(self, robot, *, max_iterations: int = 100, damping: float = 1e-5,
                 accuracy: float | None = None, restarts: int | None = None, restart_batch: int = 4,
                 pool: int = 32, screen_iterations: int = 8,
                 confirm: int = 3, agree: float | None = None, samples: int = 4096,
                 stall: float | None = None, velocity_restarts: int | None = 0, **common):
        super().__init__(robot, **common)
        check_parameters("dls", [
            bounded("max_iterations", max_iterations, 1, MAX_COUNT),
            (damping > 0, f"damping must be > 0, got {damping}"),
            bounded("restarts", restarts, 0, MAX_COUNT, none_ok=True),
            bounded("velocity_restarts", velocity_restarts, 0, MAX_COUNT, none_ok=True),
            bounded("restart_batch", restart_batch, 1, MAX_ROWS),
            bounded("pool", pool, 1, MAX_ROWS),
            bounded("confirm", confirm, 1, MAX_COUNT),
            bounded("samples", samples, 1, MAX_ROWS, why="FK samples held in memory"),
            bounded("screen_iterations", screen_iterations, 1, MAX_COUNT),
        ])
        self.max_iterations = int(max_iterations)
        self.damping = float(damping)
        self.accuracy = float(accuracy) if accuracy is not None else self.tolerance / 100.0
        self.restarts = restarts
        self.velocity_restarts = velocity_restarts
        self.restart_batch = int(restart_batch)
        self.pool = max(int(pool), self.restart_batch)
        self.screen_iterations = int(screen_iterations)
        self.confirm = int(confirm)
        self.agree = float(agree) if agree is not None else self.tolerance / 20.0
        self.samples = int(samples)
        self.stall = float(stall) if stall is not None else self.tolerance / 1000.0
        self._span = np.asarray(robot.upper - robot.lower, dtype=float)
        self._scale = float(robot.workspace.scale)
        self._cols = self._span / self._scale  # Jacobian column scaling to normalised units
        self._edge = 1e-12 * np.maximum(self._span, 1e-300)  # "on the limit" within round-off
        model = robot.to_pinocchio()
        self._model, self._data, self._tool = model, model.createData(), model.getFrameId("tool")
        self._table: tuple[np.ndarray, np.ndarray] | None = None  # (Q (S, n), tool points (S, 3))

    def velocity(self, q_actual, xdot_target, dt: float, **kwargs):
        """Eq. (4) as in :class:`Solver`, with ``velocity_restarts`` instead of ``restarts``."""
        restarts, self.restarts = self.restarts, self.velocity_restarts
        try:
            return super().velocity(q_actual, xdot_target, dt, **kwargs)
        finally:
            self.restarts = restarts

    # ---- one start: Pinocchio's compiled Jacobian, small dense algebra -------------------------
    def _residual_one(self, q: np.ndarray, request: SolveRequest):
        """Normalised error ``(m,)``, Jacobian ``(m, n)`` (columns times joint ranges), position error [m].

        With per-axis ``weights`` the position rows are weighted (``W e``, ``W J``) and the position error
        is the weighted one, ``|W e|``: every threshold below (``accuracy``, ``stall``, the tolerance)
        then applies to it."""
        import pinocchio as pin

        jac = pin.computeFrameJacobian(self._model, self._data, q, self._tool, pin.LOCAL_WORLD_ALIGNED)
        placement = self._data.oMf[self._tool]  # updated by computeFrameJacobian's own FK pass
        ep = request.target - placement.translation
        jp = jac[:3]
        if request.weights is not None:  # the task-oriented cost: a weighted least squares
            ep, jp = ep * request.weights, jp * request.weights[:, None]
        err = math.sqrt(float(ep @ ep))
        if request.rotation is None:
            return ep / self._scale, jp * self._cols, err
        w = request.orientation_weight
        er = pin.log3(request.rotation @ placement.rotation.T)  # world-frame rotation error [rad]
        e = np.concatenate([ep, w * er]) / self._scale
        j = np.concatenate([jp, w * jac[3:]]) * self._cols
        return e, j, err

    def _lm_one(self, q: np.ndarray, request: SolveRequest) -> tuple[np.ndarray, float, float, int]:
        """Bounded LM from one start to stationarity: ``(q, cost, position error [m], iterations)``."""
        lower, upper, span = self.robot.lower, self.robot.upper, self._span
        q = np.clip(q, lower, upper)
        e, jac, err = self._residual_one(q, request)
        cost = float(e @ e)
        eye = np.eye(e.shape[0])
        span_safe = np.where(span > 0, span, 1.0)
        mu, nu, slow, it = 1.0, 2.0, 0, 0
        position_only = request.rotation is None
        zones = self.zone_check
        clear = not zones or zones.depth(q) == 0.0  # once clear, every step is projected to stay clear
        while it < self.max_iterations and not (position_only and err <= self.accuracy):
            if request.clock() > request.deadline:
                break
            it += 1
            lam = mu * (cost + self.damping)  # grows with the error: small steps far from a solution
            at_lo, at_hi = q <= lower + self._edge, q >= upper - self._edge
            bounded = bool(at_lo.any() or at_hi.any())
            free = np.ones(q.shape[0], dtype=bool)
            while True:  # active set: freeze joints on a limit whose step pushes them outwards
                jm = jac[:, free]
                du = np.zeros(q.shape[0])
                du[free] = jm.T @ np.linalg.solve(jm @ jm.T + lam * eye, e)
                if not bounded:
                    break
                blocked = free & ((at_lo & (du < 0)) | (at_hi & (du > 0)))
                if not blocked.any():
                    break
                free &= ~blocked
                if not free.any():
                    break
            trial = np.clip(q + du * span, lower, upper)
            if zones and clear:  # the projection step: back along the step to a clear point, or refuse it
                trial = zones.back_off(q, trial)
                if trial is None:
                    mu, nu = mu * nu, nu * 2.0
                    if mu > 1e10:
                        break
                    continue
            e_t, jac_t, err_t = self._residual_one(trial, request)
            cost_t = float(e_t @ e_t)
            if cost_t < cost:
                # Nielsen's update: shrink the damping as far as the linear model proved right.
                r_lin = e - jac @ ((trial - q) / span_safe)
                predicted = cost - float(r_lin @ r_lin)
                rho = (cost - cost_t) / predicted if predicted > 0 else 0.0
                mu, nu = max(mu * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), 1e-9), 2.0
                # Stationary: two accepted steps in a row that each buy less than `stall` metres.
                gain = (math.sqrt(cost) - math.sqrt(cost_t)) * self._scale
                slow = slow + 1 if gain <= self.stall else 0
                q, e, jac, err, cost = trial, e_t, jac_t, err_t, cost_t
                if zones and not clear:
                    clear = zones.depth(q) == 0.0
                if slow >= 2:
                    break
            else:
                mu, nu = mu * nu, nu * 2.0
                if mu > 1e10:  # no descent step at any damping: a (constrained) stationary point
                    break
        return q, cost, err, it

    # ---- many starts at once: numpy's batched Jacobian, for screening restart seeds --------------
    def _residual(self, qs, request: SolveRequest):
        """Batched :meth:`_residual_one`: ``(K, m)``, ``(K, m, n)``, ``(K,)``."""
        frames, tool = self.robot.joint_frames_batch(qs)
        p = tool[:, :3, 3]
        z, o = frames[:, :, :3, 2], frames[:, :, :3, 3]  # joint axes and origins, world frame (K, n, 3)
        rev = self.robot.revolute[None, :, None]
        jv = np.where(rev, np.cross(z, p[:, None, :] - o), z).transpose(0, 2, 1)
        ep = request.target - p
        if request.weights is not None:
            ep, jv = ep * request.weights, jv * request.weights[:, None]
        pos_err = np.linalg.norm(ep, axis=1)
        if request.rotation is None:
            return ep / self._scale, jv * self._cols, pos_err
        w = request.orientation_weight
        jw = np.where(rev, z, 0.0).transpose(0, 2, 1)
        er = _log3_batch(request.rotation[None] @ tool[:, :3, :3].transpose(0, 2, 1))
        e = np.concatenate([ep, w * er], axis=1) / self._scale
        j = np.concatenate([jv, w * jw], axis=1) * self._cols
        return e, j, pos_err

    def _bounded_step(self, qs, e, jac, lam):
        """Batched step in normalised joints ``(K, n)``, with the same active set as :meth:`_lm_one`."""
        at_lo, at_hi = qs <= self.robot.lower + self._edge, qs >= self.robot.upper - self._edge
        free = np.ones(qs.shape, dtype=bool)
        eye = np.eye(jac.shape[1])
        for _ in range(self.robot.n + 1):
            jm = jac * free[:, None, :]
            a = jm @ jm.transpose(0, 2, 1) + lam[:, None, None] * eye
            du = np.einsum("kmn,km->kn", jm, np.linalg.solve(a, e[..., None])[..., 0])
            blocked = free & ((at_lo & (du < 0)) | (at_hi & (du > 0)))
            if not blocked.any():
                break
            free &= ~blocked
        return du * free

    def _lm(self, q0: np.ndarray, request: SolveRequest, max_iterations: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """``max_iterations`` batched LM steps on K starts ``(K, n)``: ``(q, cost, pos_err, iterations)``."""
        q = self.robot.clamp(q0)
        e, jac, pos_err = self._residual(q, request)
        cost = np.einsum("km,km->k", e, e)
        mu = np.ones(q.shape[0])
        slow = np.zeros(q.shape[0], dtype=int)
        active = pos_err > self.accuracy
        zones = self.zone_check
        clear = zones.penetration(q) == 0.0 if zones else None  # clear rows stay clear: a step in is refused
        iterations = 0
        for _ in range(max_iterations):
            if not active.any() or request.clock() > request.deadline:
                break
            idx = np.flatnonzero(active)
            iterations += 1
            lam = mu[idx] * (cost[idx] + self.damping)  # grows with the error: small steps far away
            du = self._bounded_step(q[idx], e[idx], jac[idx], lam)
            trial = np.clip(q[idx] + du * self._span, self.robot.lower, self.robot.upper)
            e_t, jac_t, err_t = self._residual(trial, request)
            cost_t = np.einsum("km,km->k", e_t, e_t)
            better = cost_t < cost[idx]
            if zones:
                clear_t = zones.penetration(trial) == 0.0
                better &= clear_t | ~clear[idx]
                clear[idx] |= better & clear_t
            gain = cost[idx] - cost_t
            acc = idx[better]
            q[acc], e[acc], jac[acc], pos_err[acc] = trial[better], e_t[better], jac_t[better], err_t[better]
            # Stationary: accepted steps that no longer buy anything, or no descent step at any damping.
            tiny = better & (gain <= _STALL_GAIN * cost[idx] + 1e-24)
            cost[acc] = cost_t[better]
            mu[idx] = np.where(better, np.maximum(mu[idx] * 0.3, 1e-6), mu[idx] * 10.0)
            slow[idx] = np.where(tiny, slow[idx] + 1, np.where(better, 0, slow[idx]))
            done = (pos_err[idx] <= self.accuracy) & (request.rotation is None)
            stuck = (slow[idx] >= 2) | (mu[idx] > 1e10)
            active[idx[done | stuck]] = False
        return q, cost, pos_err, iterations

    # ---- restarts ---------------------------------------------------------------------------------
    def _sample_table(self) -> tuple[np.ndarray, np.ndarray]:
        if self._table is None:  # drawn once per instance from its own seed, so reset() keeps it
            rng = np.random.default_rng(self.seed)
            qs = rng.uniform(self.robot.lower, self.robot.upper, size=(self.samples, self.robot.n))
            self._table = (qs, self.robot.fk_batch(qs))
        return self._table

    def _clear_table(self) -> np.ndarray:
        """Which stored samples are clear of the keep-out zones ``(S,)`` (checked once)."""
        if getattr(self, "_table_clear", None) is None:
            self._table_clear = self.zone_check.penetration(self._sample_table()[0]) == 0.0
        return self._table_clear

    def _solve(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        """The plain solve; with keep-out zones, again with the projection step if its answer penetrates."""
        return clear_first(self, request, self._solve_once)

    def _solve_once(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        best_q, best_cost, best_err, iterations = self._lm_one(request.q_seed, request)
        zones = self.zone_check
        best_in = zones.depth(best_q) > 0.0 if zones else False  # a penetrating answer loses to any clear one
        if best_err <= self.tolerance and not best_in:  # with an orientation target: as good as this start allows
            return best_q, iterations, "converged"
        table_q, table_p = self._sample_table()
        if zones:  # restarts from clear samples only
            keep = self._clear_table()
            table_q, table_p = table_q[keep], table_p[keep]
        dist = np.linalg.norm(table_p - request.target, axis=1)
        pool = min(self.pool, len(dist))
        order = np.argpartition(dist, pool - 1)[:pool] if pool else np.empty(0, dtype=int)
        order = order[np.argsort(dist[order])]  # the nearest stored samples, nearest first
        finals = [] if best_in else [math.sqrt(best_cost) * self._scale]  # cost in metres: the position error
        started, near_used, rounds = 0, 0, 0
        while request.clock() < request.deadline:
            if self.restarts is not None and started >= self.restarts:
                return best_q, iterations, (f"stationary: {started} restarts used" if started
                                            else "stationary")
            # A round screens a wide pool (the nearest unused samples, then uniform random ones) with
            # a few cheap steps, batched, and refines only the best of it: nearby samples often share
            # a basin (a redundant wrist repeats each point), so refining them all would be wasted.
            n_near = min(self.pool // 2 if rounds else self.pool, len(order) - near_used)
            uniform = (zones.clear_samples(self.rng, self.pool - n_near, self.robot.lower, self.robot.upper)
                       if zones else self.rng.uniform(self.robot.lower, self.robot.upper,
                                                      size=(self.pool - n_near, self.robot.n)))
            seeds = np.concatenate([table_q[order[near_used:near_used + n_near]], uniform])
            if len(seeds) == 0:  # the zones fill the joint box: no clear start to try
                return best_q, iterations, "stationary: no clear start"
            near_used += n_near
            rounds += 1
            q, cost, _, its = self._lm(seeds, request, self.screen_iterations)
            iterations += its
            count = self.restart_batch if self.restarts is None else min(self.restart_batch,
                                                                          self.restarts - started)
            pick = np.argsort(cost)[:count]
            started += count
            for start in q[pick]:
                q_r, cost_r, err_r, its = self._lm_one(start, request)
                iterations += its
                r_in = zones.depth(q_r) > 0.0 if zones else False
                if not r_in:
                    finals.append(math.sqrt(cost_r) * self._scale)
                if (r_in, cost_r) < (best_in, best_cost):
                    best_q, best_cost, best_err, best_in = q_r, cost_r, err_r, r_in
                if best_err <= self.tolerance and not best_in:
                    break
            if best_err <= self.tolerance and not best_in:
                return best_q, iterations, f"converged: after {started} restarts"
            best = math.sqrt(best_cost) * self._scale
            agreeing = int(np.sum(np.abs(np.asarray(finals) - best) <= self.agree))
            if agreeing >= self.confirm and not best_in:
                return best_q, iterations, (f"stationary: closest point confirmed by {agreeing} of "
                                            f"{len(finals)} starts")
        return best_q, iterations, f"time_limit: after {started} restarts"


def _log3_batch(rot: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(K, 3)`` of rotations ``(K, 3, 3)`` (angle times axis, angle in [0, pi])."""
    import pinocchio as pin

    return np.stack([pin.log3(np.ascontiguousarray(r)) for r in rot])
