"""The error grid (the paper's Fig. 5): a solver on ``n^3`` targets filling the workspace's box.

For each target of ``robot.workspace.grid(n)`` (corners included) the solver's error, its solve time
and the best achievable error (:mod:`dhkit.reports.reference`): a target is *reachable* when the
best achievable is below :data:`~dhkit.reports.reference.REACHABLE_TOLERANCE`; the solver's
*excess* error ``error - best`` is the fair measure at the unreachable box corners.

Reproducibility. A cold run (the default) solves each target from scratch: one solver instance per
process, built with ``seed`` (so its seeded tables are the same everywhere), and before each target
``reset()`` and a fresh RNG from ``(seed, target index)``. Order and process therefore do not matter:
``jobs=4`` gives the numbers of ``jobs=1``, and the same seed gives the same numbers, as long as the
solver does not stop on its wall-clock ``time_limit`` (the ``reason`` column and
``summary["time_limit_hits"]`` say when it did; a larger time limit or a generation cap removes
that dependence). A warm run visits the targets in snake order in one process, each solve starting
from the previous solution and carried state, like a path.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.model.workspace import snake_order

WITHIN = 1e-3  # [m] "within 1 mm of the best achievable", the benchmark's count
GRID_MIN, GRID_MAX = 2, 40  # targets per axis: corners need 2; 40**3 = 64 000 targets is minutes already
WARMUP_SEED = 2**31 - 1  # RNG of the throw-away warm-up solve; never a target's stream


@dataclass(frozen=True)
class GridResult:
    """One solver on one robot's grid. ``N = n**3`` targets, ``n_j`` joints; arrays in target order.

    ``targets``, ``position`` ``(N, 3)`` [m]; ``q`` ``(N, n_j)`` (SI); ``error``, ``best`` ``(N,)``
    [m]; ``time_s`` ``(N,)`` [s]; ``iterations`` ``(N,)``; ``success`` ``(N,)`` (solver's own claim,
    error <= tolerance); ``reason`` one string per target; ``settings`` the solver's name, its
    parameters, tolerance and time limit.
    """

    robot: str
    robot_fingerprint: str
    joint_names: tuple[str, ...]
    solver: str
    settings: dict[str, Any]
    n: int
    seed: int
    warm: bool
    targets: np.ndarray
    q: np.ndarray
    position: np.ndarray
    error: np.ndarray
    best: np.ndarray
    time_s: np.ndarray
    iterations: np.ndarray
    success: np.ndarray
    reason: tuple[str, ...]
    limit_violations: int
    lower: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(3))  # box of the grid [m]
    upper: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(3))

    @property
    def reachable(self) -> np.ndarray:
        from dhkit.reports.reference import REACHABLE_TOLERANCE

        return self.best < REACHABLE_TOLERANCE

    @property
    def excess(self) -> np.ndarray:
        """``error - best`` [m]; slightly negative only by round-off (the reference is the best)."""
        return self.error - self.best

    @property
    def spec(self) -> str:
        """The solver as ``--solver`` takes it: ``ga`` or ``ga:max_generations=30`` (its parameters)."""
        params = self.settings.get("params", {})
        return self.solver + (":" + ",".join(f"{k}={v}" for k, v in sorted(params.items())) if params else "")

    @property
    def label(self) -> str:
        return f"{self.robot} · {self.spec}" + (" (warm)" if self.warm else "")

    def settings_text(self) -> str:
        """The solver and its settings in one line, for plot titles."""
        s = self.settings
        parts = [f"tol {s['tolerance'] * 1e3:g} mm", f"time limit {s['time_limit'] * 1e3:g} ms"]
        parts += [f"{k}={v}" for k, v in sorted(s.get("params", {}).items())]
        parts.append(("warm, snake order" if self.warm else "cold start") + f", seed {self.seed}")
        return f"{self.solver} ({', '.join(parts)})"

    def summary(self) -> dict[str, Any]:
        """Counts and percentiles, SI units. Keys are stable (``summary.json``)."""
        reach = self.reachable
        excess = self.excess
        reasons = Counter(reason_kind(r) for r in self.reason)

        def stats(values: np.ndarray) -> dict[str, float | None]:
            if values.size == 0:
                return {"median": None, "p95": None, "max": None, "mean": None}
            return {
                "median": float(np.median(values)),
                "p95": float(np.percentile(values, 95)),
                "max": float(values.max()),
                "mean": float(values.mean()),
            }

        return {
            "robot": self.robot,
            "robot_fingerprint": self.robot_fingerprint,
            "solver": self.solver,
            "settings": self.settings,
            "n": self.n,
            "seed": self.seed,
            "warm": self.warm,
            "targets": int(self.error.size),
            "reachable": int(reach.sum()),
            "success": int(self.success.sum()),
            "success_reachable": int((self.success & reach).sum()),
            "within_1mm_of_best": int((excess <= WITHIN).sum()),
            "limit_violations": int(self.limit_violations),
            "time_limit_hits": int(sum(is_time_limit(r) for r in self.reason)),
            "reasons": dict(sorted(reasons.items())),
            "error_m": stats(self.error),
            "error_reachable_m": stats(self.error[reach]),
            "excess_m": stats(excess),
            "time_s": stats(self.time_s),
            "box": {"lower": self.lower.tolist(), "upper": self.upper.tolist()},
        }

    def rows(self) -> list[dict[str, Any]]:
        """One dict per target with the CSV's columns."""
        out = []
        reach = self.reachable
        for i in range(self.error.size):
            row: dict[str, Any] = {
                "index": i,
                "x": self.targets[i, 0],
                "y": self.targets[i, 1],
                "z": self.targets[i, 2],
            }
            row.update({f"q_{name}": self.q[i, j] for j, name in enumerate(self.joint_names)})
            row.update(
                error=self.error[i],
                best=self.best[i],
                time_s=self.time_s[i],
                reachable=bool(reach[i]),
                excess=self.excess[i],
                success=bool(self.success[i]),
                iterations=int(self.iterations[i]),
                reason=self.reason[i],
            )
            out.append(row)
        return out


def reason_kind(reason: str) -> str:
    """The solver's reason up to its details, spelled as the solver spells it (``summary["reasons"]``).

    Solvers spell a reason as one of :data:`dhkit.solvers.base.REASONS`, optionally followed by
    ``": details"``: ``"stationary: 3 restarts used"`` -> ``"stationary"``.
    """
    return reason.split(":")[0].strip() or "?"


def is_time_limit(reason: str) -> bool:
    """Whether a solver's reason says its wall-clock time limit stopped it."""
    return reason_kind(reason) == "time_limit"


def check_grid_size(n) -> None:
    """``n`` targets per axis must be an integer in ``[GRID_MIN, GRID_MAX]``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not GRID_MIN <= n <= GRID_MAX:
        raise InvalidParameterError(
            f"grid size n must be an integer from {GRID_MIN} to {GRID_MAX} (n^3 targets, corners included); got {n}"
        )


def target_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The RNG stream of target ``index``: independent of the order and process it is solved in."""
    return np.random.SeedSequence([int(seed), int(index)])


def _solver_settings(solver, params: dict[str, Any]) -> dict[str, Any]:
    return {
        "name": solver.name,
        "tolerance": solver.tolerance,
        "time_limit": solver.time_limit,
        "params": {k: v for k, v in params.items() if k not in ("tolerance", "time_limit")},
        "weights": [float(w) for w in getattr(solver, "weights", (1.0, 1.0, 1.0))],  # w_x, w_y, w_z
    }


def _warm_up(robot, solver) -> None:
    """One throw-away solve on an unreachable point, so lazy tables are not charged to a target."""
    ws = robot.workspace
    solver.reset()
    solver.rng = np.random.default_rng(WARMUP_SEED)
    solver.position(ws.upper + ws.extent, time_limit=min(solver.time_limit, 0.05))
    solver.reset()


def _solve_cold(robot, solver, targets: np.ndarray, indices: np.ndarray, seed: int) -> list[tuple]:
    out = []
    for index in indices:
        solver.reset()
        solver.rng = np.random.default_rng(target_seed(seed, int(index)))
        res = solver.position(targets[index])
        out.append((int(index), res))
    return out


def _pack(results: list[tuple]) -> list[tuple]:
    """IKResults to plain tuples (cheap to pickle between processes)."""
    return [
        (i, np.asarray(r.q), np.asarray(r.position), r.error, r.time_s, r.iterations, r.success, r.reason)
        for i, r in results
    ]


def _worker_solver(key_of_robot: str, spec, workspace, solver_name: str, params: dict[str, Any], seed: int):
    """The robot and warmed-up solver of one grid run, built once per worker process."""
    from dhkit.model.robot import Robot
    from dhkit.parallel import worker_cache
    from dhkit.solvers.base import make_solver

    def build():
        robot = Robot(spec)
        robot.__dict__["workspace"] = workspace  # the parent's (cached_property): no recomputation
        solver = make_solver(solver_name, robot, seed=seed, **params)
        _warm_up(robot, solver)
        return robot, solver

    key = ("grid", key_of_robot, solver_name, repr(sorted(params.items())), seed)
    return worker_cache(key, build)


def _grid_chunk(task: tuple) -> list[tuple]:
    """One executor task: targets ``indices`` of one grid run, solved cold."""
    key_of_robot, spec, workspace, solver_name, params, seed, targets, indices = task
    robot, solver = _worker_solver(key_of_robot, spec, workspace, solver_name, params, seed)
    return _pack(_solve_cold(robot, solver, targets, indices, seed))


def solve_grid(
    robot,
    solver_name="memetic",
    *,
    n: int = 8,
    seed: int = 0,
    jobs: int = 1,
    warm: bool = False,
    params: dict[str, Any] | None = None,
    reference=None,
    progress: Callable[[int], None] | None = None,
    chunk: int = 8,
) -> GridResult:
    """Run ``solver_name`` on the ``n**3`` grid of ``robot``'s workspace box; see the module docstring.

    ``solver_name``: a registered name, or a :class:`~dhkit.solvers.base.Solver` subclass (one process).

    ``params``: the solver's constructor parameters (``tolerance``, ``time_limit``, ...). ``reference``:
    a :class:`~dhkit.reports.reference.Reference` for the grid (default: computed or read from the
    cache). ``progress(k)`` is called as ``k`` more targets are done.
    """
    from dhkit.model.fingerprint import fingerprint
    from dhkit.reports.reference import reference as compute_ref
    from dhkit.solvers.base import make_solver

    check_grid_size(n)
    if seed < 0:
        raise InvalidParameterError(f"seed must be >= 0, got {seed}")
    if jobs < 1:
        raise InvalidParameterError(f"jobs must be >= 1, got {jobs}")
    if warm and jobs > 1:
        raise InvalidParameterError("a warm run follows the snake path in one process: use jobs=1")
    params = dict(params or {})
    params.pop("seed", None)
    targets = robot.workspace.grid(n)
    ref = reference if reference is not None else compute_ref(robot, targets)
    if ref.error.shape != (targets.shape[0],):
        raise InvalidParameterError(f"reference has {ref.error.shape[0]} targets; the grid has {targets.shape[0]}")
    solver = make_solver(solver_name, robot, seed=seed, **params)  # also validates the parameters
    settings = _solver_settings(solver, params)
    if not isinstance(solver_name, str) and jobs > 1:
        raise InvalidParameterError("jobs > 1 needs a registered solver name (the workers look it up)")
    count = targets.shape[0]
    packed: list[tuple] = []
    if warm:
        _warm_up(robot, solver)
        for index in snake_order(n):
            res = solver.position(targets[index])
            packed.extend(_pack([(int(index), res)]))
            if progress:
                progress(1)
    elif jobs == 1:
        _warm_up(robot, solver)
        for start in range(0, count, chunk):
            idx = np.arange(start, min(start + chunk, count))
            packed.extend(_pack(_solve_cold(robot, solver, targets, idx, seed)))
            if progress:
                progress(idx.size)
    else:
        packed = _solve_parallel(robot, solver_name, params, seed, targets, jobs, chunk, progress)
    packed.sort(key=lambda row: row[0])
    if [row[0] for row in packed] != list(range(count)):
        raise RuntimeError("grid run lost targets")  # a bug, not a user error
    q = np.array([row[1] for row in packed]).reshape(count, robot.n)
    violations = int(np.sum(np.any((q < robot.lower - 1e-9) | (q > robot.upper + 1e-9), axis=1)))
    arrays = dict(
        q=q,
        position=np.array([row[2] for row in packed]),
        error=np.array([row[3] for row in packed], dtype=float),
        time_s=np.array([row[4] for row in packed], dtype=float),
        iterations=np.array([row[5] for row in packed], dtype=np.int64),
        success=np.array([row[6] for row in packed], dtype=bool),
    )
    for arr in arrays.values():
        arr.setflags(write=False)
    return GridResult(
        robot=robot.name,
        robot_fingerprint=fingerprint(robot.spec),  # the protocol's 16 hex digits: one fingerprint everywhere
        joint_names=tuple(robot.joint_names),
        solver=solver.name,
        settings=settings,
        n=n,
        seed=seed,
        warm=warm,
        targets=targets,
        best=np.asarray(ref.error),
        reason=tuple(row[7] for row in packed),
        limit_violations=violations,
        lower=np.array(robot.workspace.lower),
        upper=np.array(robot.workspace.upper),
        **arrays,
    )


def _solve_parallel(robot, solver_name, params, seed, targets, jobs, chunk, progress) -> list[tuple]:
    """Chunks of targets on ``jobs`` Dask workers (:mod:`dhkit.parallel`, as ``dhkit sweep``)."""
    from dhkit.model.fingerprint import robot_key
    from dhkit.parallel import run_parallel

    count = targets.shape[0]
    tasks = [
        (robot_key(robot.spec), robot.spec, robot.workspace, solver_name, params, seed, targets,
         np.arange(i, min(i + chunk, count)))
        for i in range(0, count, chunk)
    ]
    done = (lambda _index, rows: progress(len(rows))) if progress else None
    results = run_parallel(_grid_chunk, tasks, jobs=jobs, progress=done)
    return [row for rows in results for row in rows]
