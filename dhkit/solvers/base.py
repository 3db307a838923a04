"""The mapping-solver interface (the paper's ``Solver``, its equations (3) and (4)) and the registry.

Every solver implements one method, :meth:`Solver._solve`; the base class owns what every solver
must get right the same way: argument checks, the deadline, clamping to the joint limits, the FK
verification of the reached point, the honest ``success`` flag, and the velocity mode built on the
position solve (the paper's equations (7) and (9)).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, ClassVar

import numpy as np

from dhkit.errors import InvalidParameterError, UnknownSolverError
from dhkit.model.dh import rpy_matrix
from dhkit.solvers.zones import ZoneCheck

DEFAULT_TOLERANCE = 1e-3  # [m] a target counts as reached within 1 mm
DEFAULT_WEIGHTS = (1.0, 1.0, 1.0)  # (w_x, w_y, w_z): the position error counts alike along every axis
# Every IKResult.reason is one of these words, optionally followed by ": details".
REASONS = ("converged", "stationary", "time_limit", "max_iterations", "max_generations", "diverged")
ENTRY_POINT_GROUP = "dhkit.solvers"


@dataclass(frozen=True)
class IKResult:
    """The outcome of one solve. Shapes: ``q``, ``qdot`` ``(n,)``; ``position``, ``target`` ``(3,)``.

    ``q`` is always inside the joint limits. ``error`` is ``|target - FK(q)|`` [m], computed by the
    base class from FK, never taken from the solver; ``success`` is ``error <= tolerance``.
    In velocity mode ``qdot`` is ``(q - q_actual) / dt`` [rad/s or m/s], else ``None``.
    """

    q: np.ndarray
    position: np.ndarray
    target: np.ndarray
    error: float
    success: bool
    iterations: int
    time_s: float
    reason: str
    solver: str
    tolerance: float
    qdot: np.ndarray | None = None
    orientation_error: float | None = None  # [rad], when an orientation target was given
    # [m] |W (target - FK(q))| with W = diag(weights) / max(weights), when the solver has non-default
    # weights; then ``success`` is ``weighted_error <= tolerance`` (see docs/solvers.md, Weights)
    weighted_error: float | None = None
    # the keep-out zones (``<keepout>``) that ``q`` penetrates: empty when clear. A solver answers inside a
    # zone only when it found no clear configuration; then ``success`` is False. ``penetration`` [m]: the
    # summed depth (KeepOut.penetration_batch), 0 when clear.
    zones_hit: tuple[str, ...] = ()
    penetration: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The stable JSON form (SI units) used by ``dhkit ik --json``."""
        return {
            "target": self.target.tolist(), "q": self.q.tolist(), "position": self.position.tolist(),
            "error": self.error, "success": self.success, "solver": self.solver, "time_s": self.time_s,
            "reason": self.reason, "iterations": self.iterations,
            **({"qdot": self.qdot.tolist()} if self.qdot is not None else {}),
            **({"orientation_error": self.orientation_error} if self.orientation_error is not None else {}),
            **({"weighted_error": self.weighted_error} if self.weighted_error is not None else {}),
            **({"zones_hit": list(self.zones_hit), "penetration": self.penetration} if self.zones_hit else {}),
        }


@dataclass(frozen=True)
class SolveRequest:
    """What :meth:`Solver._solve` receives. ``q_seed`` ``(n,)`` is inside the limits."""

    target: np.ndarray  # (3,) world frame [m]
    q_seed: np.ndarray  # (n,)
    deadline: float  # the ``clock()`` value by which to return
    rotation: np.ndarray | None = None  # (3, 3) desired tool orientation in the world frame
    orientation_weight: float = 0.0  # [m/rad]: how much 1 rad of orientation error counts
    extras: dict = field(default_factory=dict)
    # (3,) per-axis weights of the position error, normalised to a largest weight of 1, or None for
    # the default (1, 1, 1): solvers minimise |weights * (target - p)| (see :func:`weigh`)
    weights: np.ndarray | None = None
    # the solver's clock (:attr:`Solver.clock`): every deadline check reads ``request.clock()``, never the
    # wall clock directly, so that an injected clock (one that counts work) decides when a solve stops
    clock: Callable[[], float] = time.perf_counter


class Solver(ABC):
    """Base class of every mapping solver: ``position`` (eq. 3) and ``velocity`` (eq. 4).

    Arguments common to all solvers: ``tolerance`` [m] (what ``success`` means; ``orientation_tolerance``
    [rad], if given, is asked of an orientation target too), ``time_limit`` [s]
    (a per-call cap, overridable per call), ``seed`` (solvers with randomness own a seeded RNG),
    ``weights`` ``(w_x, w_y, w_z)`` (the task-oriented cost: per-axis weights of the position error,
    positive and finite, default ``(1, 1, 1)``; a string ``"1,1,4"`` is accepted too). Only their ratios
    count: the solver minimises ``|W e|`` with ``W = diag(weights) / max(weights)``, and ``success``
    means ``|W e| <= tolerance``: the most heavily weighted axis within ``tolerance``, an axis weighted
    ``k`` times less within ``k tolerance``. ``zones`` (default True): keep the answers out of the
    robot's keep-out zones (:mod:`dhkit.solvers.zones`); False ignores them.
    """

    name: ClassVar[str] = "base"

    def __init__(self, robot, *, tolerance: float = DEFAULT_TOLERANCE, time_limit: float = 0.1,
                 seed: int | None = 0, orientation_weight: float = 0.0, orientation_tolerance: float | None = None,
                 weights: tuple[float, float, float] | str = DEFAULT_WEIGHTS, zones: bool = True):
        if not (tolerance > 0 and math.isfinite(tolerance)):
            raise InvalidParameterError(f"tolerance must be a finite number > 0 m, got {tolerance}")
        if not time_limit > 0:
            raise InvalidParameterError(f"time_limit must be > 0 s, got {time_limit}")
        if not orientation_weight >= 0:
            raise InvalidParameterError(f"orientation_weight must be >= 0 m/rad, got {orientation_weight}")
        if orientation_tolerance is not None and not orientation_tolerance > 0:
            raise InvalidParameterError(f"orientation_tolerance must be > 0 rad, got {orientation_tolerance}")
        self.weights = parse_weights(weights, f"{self.name}: weights")  # (3,) as given, read-only
        # normalised to a largest weight of 1; None when all are equal (the unweighted paths, bit for bit)
        self._weights = None if np.all(self.weights == self.weights[0]) else self.weights / self.weights.max()
        self.robot = robot
        self.zone_check = ZoneCheck(robot, bool(zones))  # falsy when the robot has no zones (or zones=False)
        self.tolerance = float(tolerance)
        self.time_limit = float(time_limit)
        self.seed = seed
        self.orientation_weight = float(orientation_weight)
        # [rad] with an orientation target, success also needs orientation_error <= this (None: not asked)
        self.orientation_tolerance = None if orientation_tolerance is None else float(orientation_tolerance)
        self.rng = np.random.default_rng(seed)
        self._last_q: np.ndarray | None = None
        # The clock the deadline and ``time_s`` are measured on (every solver reads it through
        # ``request.clock``); a test may inject one that counts work, or time.thread_time (CPU, not wall).
        self.clock: Callable[[], float] = time.perf_counter
        # Built now, not inside the first solve's time limit: the workspace sample, Pinocchio (its
        # import, ~0.5 s, and the model) and the batch-FK constants, all cached on the robot.
        robot.workspace  # noqa: B018
        robot.fk(robot.home)
        robot.fk_batch(robot.home[None])

    def reset(self) -> None:
        """Forget the warm-start state (last solution, population); re-seed the RNG."""
        self.rng = np.random.default_rng(self.seed)
        self._last_q = None

    @abstractmethod
    def _solve(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        """Return ``(q, iterations, reason)``; ``q`` need not be clamped, the base class does it."""

    # ---- eq. (3): theta_d = f_p^-1(x_ds) ------------------------------------------------------------
    def position(self, x_target, *, q_seed=None, rpy=None, orientation_weight: float | None = None,
                 time_limit: float | None = None, rotation=None) -> IKResult:
        """Joint positions for tool position ``x_target`` ``(3,)`` [m], optionally with an orientation.

        The orientation is ``rpy`` (roll-pitch-yaw [rad]) or ``rotation``: a 3x3 rotation matrix, a 4x4
        transform (its rotation part), a quaternion ``(x, y, z, w)`` or a Pinocchio ``SE3``
        (:func:`dhkit.model.rotation.as_rotation`; used as given, no Euler angles in between).
        ``x_target`` may itself be a full pose, a 4x4 transform or an ``SE3``: then it gives both.
        ``q_seed`` defaults to the previous solution (warm start), then to the robot's home.
        """
        start = self.clock()
        target, rotation = _pose_target(x_target, rpy, rotation)
        if q_seed is None:
            q_seed = self._last_q if self._last_q is not None else self.robot.home
        q_seed = self.robot.clamp(self.robot.check_q(q_seed))
        weight = self.orientation_weight if orientation_weight is None else float(orientation_weight)
        if rotation is not None and weight == 0.0:
            weight = 0.1 * self.robot.workspace.reach  # 1 rad counts like 10 % of the reach
        limit = self.time_limit if time_limit is None else float(time_limit)
        request = SolveRequest(target, q_seed, start + limit, rotation, weight, weights=self._weights,
                               clock=self.clock)
        q, iterations, reason = self._solve(request)
        return self._result(request, q, iterations, reason, start)

    # ---- eq. (4): thetadot_d = f_v^-1(theta_a, xdot_ds) ---------------------------------------------
    def velocity(self, q_actual, xdot_target, dt: float, *, rpy=None, orientation_weight=None,
                 time_limit: float | None = None, rotation=None) -> IKResult:
        """Joint velocities moving the tool at ``xdot_target`` ``(3,)`` [m/s] for ``dt`` [s].

        The paper's eq. (7) target ``x_t = x_a + xdot dt`` solved from ``q_actual``, then eq. (9)
        ``thetadot_d = (theta_f - theta_a) / dt``.
        """
        q_actual = self.robot.check_q(q_actual)
        xdot = _vector(xdot_target, 3, "xdot_target")
        if not dt > 0:
            raise InvalidParameterError(f"dt must be > 0 s, got {dt}")
        x_actual = self.robot.position(q_actual)
        result = self.position(x_actual + xdot * dt, q_seed=self.robot.clamp(q_actual), rpy=rpy,
                               orientation_weight=orientation_weight, time_limit=time_limit, rotation=rotation)
        qdot = (result.q - q_actual) / dt
        return _replace(result, qdot=qdot)

    def _succeeded(self, error: float, orientation_error: float | None) -> bool:
        if error > self.tolerance:
            return False
        return orientation_error is None or self.orientation_tolerance is None \
            or orientation_error <= self.orientation_tolerance

    def _result(self, request: SolveRequest, q, iterations: int, reason: str, start: float) -> IKResult:
        # numpy's ufuncs and methods rather than its Python-level wrappers (np.clip, np.all, np.trace,
        # np.linalg.norm: a few µs each, a tenth of a 0.1 ms solve); the same numbers bit for bit
        robot = self.robot
        q = np.minimum(np.maximum(np.asarray(q, dtype=float).reshape(robot.n), robot.lower), robot.upper)
        if not np.isfinite(q).all():  # a solver that diverged falls back to where it started
            q, reason = request.q_seed.copy(), "diverged"
        placement = robot.fk(q)  # Pinocchio: ~3 µs, a tenth of the numpy batch path for one q
        position = placement[:3, 3]
        delta = request.target - position
        error = math.sqrt(delta @ delta)  # = np.linalg.norm (sqrt of the dot product)
        weighted_error = None
        if request.weights is not None:
            delta = request.weights * delta
            weighted_error = math.sqrt(delta @ delta)
        orientation_error = None
        if request.rotation is not None:
            cos = ((request.rotation.T @ placement[:3, :3]).trace() - 1) / 2
            orientation_error = math.acos(min(max(cos, -1.0), 1.0))
        # zones_hit says where the answer is whatever the solver kept out of: also with zones=False (then it
        # does not count against success: the zones were not asked for)
        zones_hit = self.zone_check.hits(q) if self.zone_check else self.zone_check.report(q)
        penetration = 0.0 if not zones_hit else (
            self.zone_check.depth(q) if self.zone_check else self.zone_check.report_depth(q))
        self._last_q = q
        q.setflags(write=False)
        return IKResult(q=q, position=position, target=request.target, error=error,
                        success=self._succeeded(error if weighted_error is None else weighted_error,
                                                orientation_error) and not (zones_hit and self.zone_check),
                        iterations=int(iterations),
                        time_s=self.clock() - start, reason=reason, solver=self.name,
                        tolerance=self.tolerance, orientation_error=orientation_error,
                        weighted_error=weighted_error, zones_hit=zones_hit, penetration=penetration)


MAX_ROWS = 100_000  # the most configurations a solver may hold or evaluate at once (population, samples)
MAX_COUNT = 1_000_000  # the most steps, restarts or cells a count parameter may ask for


def check_parameters(solver: str, checks) -> None:
    """Raise :class:`InvalidParameterError` ``"solver: message"`` for the first ``(ok, message)`` not ok.

    Size and count parameters use :func:`bounded` checks, so that every solver refuses an out-of-range
    size the same way and says the bound (a population of 1e12 is a clear error, not a numpy
    ``_ArrayMemoryError`` for 36 TiB).
    """
    for ok, message in checks:
        if not ok:
            raise InvalidParameterError(f"{solver}: {message}")


def bounded(name: str, value, low: int, high: int, *, none_ok: bool = False, why: str = "") -> tuple[bool, str]:
    """A check for :func:`check_parameters`: ``value`` is a whole number in ``[low, high]`` (or None).

    ``why`` says what the upper bound protects (shown in the message), e.g. the memory of one generation.
    """
    if value is None and none_ok:
        return True, ""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and bool(np.isfinite(value)) and float(value).is_integer() and low <= value <= high
    shown = f"{value:g}" if isinstance(value, (float, np.floating)) else repr(value)
    bound = f"a whole number in [{low}, {high}]" + (" or None" if none_ok else "")
    return ok, f"{name} must be {bound}{f' ({why})' if why else ''}, got {shown}"


def parse_weights(value, what: str = "weights") -> np.ndarray:
    """Per-axis weights ``(w_x, w_y, w_z)`` from a sequence or a string ``"1,1,4"``: a read-only ``(3,)``.

    Raises :class:`InvalidParameterError` ``"<what> must be 3 positive finite numbers w_x,w_y,w_z, got ..."``.
    """
    message = f"{what} must be 3 positive finite numbers w_x,w_y,w_z (e.g. 1,1,4), got {value!r}"
    if isinstance(value, str):
        parts = [p for p in value.replace(";", ",").replace(" ", ",").split(",") if p]
        try:
            value = [float(p) for p in parts]
        except ValueError:
            raise InvalidParameterError(message) from None
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidParameterError(message) from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise InvalidParameterError(message)
    arr.setflags(write=False)
    return arr


def weigh(request: SolveRequest, error: np.ndarray) -> np.ndarray:
    """Position errors ``(..., 3)`` times the request's normalised weights (unchanged when unweighted)."""
    return error if request.weights is None else error * request.weights


def _pose_target(x_target, rpy, rotation) -> tuple[np.ndarray, np.ndarray | None]:
    """``(target (3,), rotation (3, 3) or None)`` of :meth:`Solver.position`'s arguments."""
    from dhkit.model.rotation import as_pose, as_rotation

    full = as_pose(x_target, "x_target")
    given = [name for name, v in (("rpy", rpy), ("rotation", rotation)) if v is not None]
    if full is not None:
        given = ["a pose as x_target", *given]
    if len(given) > 1:
        raise InvalidParameterError(f"give one orientation, not {' and '.join(given)}")
    if full is not None:
        return _vector(full[0], 3, "x_target"), full[1]
    target = _vector(x_target, 3, "x_target")
    if rpy is not None:
        return target, rpy_matrix(*_vector(rpy, 3, "rpy"))
    return target, None if rotation is None else as_rotation(rotation, "rotation")


def _vector(value, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise InvalidParameterError(f"{what} has shape {arr.shape}; expected ({n},)")
    if not np.isfinite(arr).all():
        raise InvalidParameterError(f"{what} has a non-finite value: {arr.tolist()}")
    return arr


def _replace(result: IKResult, **changes) -> IKResult:
    from dataclasses import replace

    return replace(result, **changes)


# ---- registry -----------------------------------------------------------------------------------------
_BUILTIN = {
    "ga": "dhkit.solvers.ga:GASolver",
    "memetic": "dhkit.solvers.memetic:MemeticSolver",
    "dls": "dhkit.solvers.dls:DLSSolver",
    "placo": "dhkit.solvers.placo_ik:PlacoSolver",
    "placo-best": "dhkit.solvers.placo_ik:PlacoBestSolver",
}


def _load(spec: str):
    module, _, attr = spec.partition(":")
    import importlib

    return getattr(importlib.import_module(module), attr)


def _plugins() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_solvers() -> list[str]:
    """Names of the built-in solvers and of those that installed packages add (``dhkit.solvers``)."""
    return sorted(set(_BUILTIN) | set(_plugins()))


def get_solver_class(name: str) -> type[Solver]:
    """The solver class registered under ``name``."""
    if name in _BUILTIN:
        return _load(_BUILTIN[name])
    plugins = _plugins()
    if name in plugins:
        cls = plugins[name].load()
        if not (isinstance(cls, type) and issubclass(cls, Solver)):
            raise UnknownSolverError(f"entry point '{name}' in group {ENTRY_POINT_GROUP} is not a Solver subclass")
        return cls
    raise UnknownSolverError(f"no solver named '{name}'; available: {', '.join(available_solvers())}")


def solver_parameters(cls: type[Solver]) -> dict[str, Any]:
    """The keyword parameters a solver class takes, with their defaults (over its whole MRO)."""
    import inspect

    params: dict[str, Any] = {}
    for klass in reversed(cls.__mro__):
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        for p in list(inspect.signature(init).parameters.values())[2:]:  # past self, robot
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD):
                params[p.name] = None if p.default is p.empty else p.default
    return params


def make_solver(name: str | type[Solver], robot, **params) -> Solver:
    """An instance of the solver ``name`` for ``robot``; ``params`` are its documented parameters.

    ``name`` may also be a :class:`Solver` subclass itself (a solver not registered anywhere).
    An unknown parameter raises :class:`InvalidParameterError` listing the valid ones.
    """
    if isinstance(name, type):
        if not issubclass(name, Solver):
            raise UnknownSolverError(f"{name.__qualname__} is not a dhkit.solvers.Solver subclass")
        cls, name = name, getattr(name, "name", name.__qualname__)
    else:
        cls = get_solver_class(name)
    valid = solver_parameters(cls)
    unknown = sorted(set(params) - set(valid))
    if unknown:
        listing = ", ".join(f"{k}={v!r}" for k, v in valid.items())
        raise InvalidParameterError(f"solver '{name}' has no parameter '{unknown[0]}'; valid (defaults): {listing}")
    try:
        return cls(robot, **params)
    except TypeError as exc:
        raise InvalidParameterError(f"solver '{name}': {exc}") from None
