"""The best achievable position error per target: the yardstick of the benchmark and the reports.

Not a solver under test: it may take seconds, and it is cached on disk. For each target ``t`` it
estimates ``min_{lower <= q <= upper} |t - p(q)|`` [m] in two stages:

1. dense FK sampling: a joint-space grid plus seeded uniform samples within the limits
   (``robot.fk_batch``); the nearest samples to each target are the starts;
2. multi-start bounded Levenberg-Marquardt (projected, with an active set: a joint on a limit whose
   gradient pushes outward is frozen for that step), vectorised over all starts of all targets with
   ``robot.position_jacobian_batch``; a step is kept only if it lowers the error, so the result is
   never worse than the best sample.

On a robot with keep-out zones (``robot.keepout``) the minimum is over the *clear* configurations, as
the solvers' answers are (arm only, like theirs): penetrating samples are dropped and an LM step that
would enter a zone is refused like one that does not lower the error, so every start and every kept
step is clear. That makes the reference an upper bound of the true clear optimum near a zone's surface.

A target is *reachable* when its best achievable error is below :data:`REACHABLE_TOLERANCE`
(0.1 mm): a reachable target converges to ~1e-12 m, an unreachable one stays at its distance to the
nearest reachable point, so the threshold only has to separate those two.

Cache: ``$DHKIT_CACHE_DIR/reference/`` (default ``~/.cache/dhkit``), one ``.npz`` per key; the key
hashes the robot (:func:`dhkit.model.fingerprint.robot_key`: D-H table, limits, base and tool, zones,
sub-chain, ...), the targets' bytes, the algorithm's settings and :data:`ALGORITHM_VERSION`. Files are
written to a temporary name and renamed, so concurrent processes never read a half-written file.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.model.fingerprint import robot_key

log = logging.getLogger(__name__)

ALGORITHM_VERSION = 1  # bump when the algorithm changes: old cache files are then ignored
REACHABLE_TOLERANCE = 1e-4  # [m] best achievable error below which a target counts as reachable
DEFAULT_SAMPLES = 60_000  # uniform FK samples, on top of the joint-space grid
DEFAULT_STARTS = 8  # refinement starts per target (the best of the screened pool)
POOL_FACTOR = 8  # the nearest POOL_FACTOR * starts samples are screened
SCREEN_ITERATIONS = 15  # cheap LM steps on the pool before picking the starts
DEFAULT_ITERATIONS = 150  # LM iterations at most
DEFAULT_SEED = 0


@dataclass(frozen=True)
class Reference:
    """The best achievable solution per target. Shapes: ``N`` targets, ``n`` joints.

    ``error`` ``(N,)`` [m] = ``|targets - position|``; ``q`` ``(N, n)`` inside the limits reaches
    ``position`` ``(N, 3)``; ``sample_error`` ``(N,)`` [m] is the best of the dense samples alone
    (``error <= sample_error`` always); ``reachable`` ``(N,)`` is ``error < REACHABLE_TOLERANCE``.
    """

    targets: np.ndarray
    error: np.ndarray
    q: np.ndarray
    position: np.ndarray
    sample_error: np.ndarray

    @property
    def reachable(self) -> np.ndarray:
        return self.error < REACHABLE_TOLERANCE


def cache_dir() -> Path:
    """Where references are cached: ``$DHKIT_CACHE_DIR/reference`` or ``~/.cache/dhkit/reference``."""
    root = os.environ.get("DHKIT_CACHE_DIR") or str(Path.home() / ".cache" / "dhkit")
    return Path(root).expanduser() / "reference"


def _key(robot, targets: np.ndarray, samples: int, starts: int, iterations: int, seed: int) -> str:
    h = hashlib.sha256()
    h.update(robot_key(robot.spec).encode())  # everything of the robot, the zones included
    h.update(np.ascontiguousarray(targets, dtype=np.float64).tobytes())
    h.update(repr((ALGORITHM_VERSION, samples, starts, iterations, seed)).encode())
    return h.hexdigest()[:32]


def best_achievable(robot, targets, **kwargs) -> np.ndarray:
    """Best achievable position error ``(N,)`` [m] for targets ``(N, 3)``; see :func:`reference`."""
    return reference(robot, targets, **kwargs).error


def reference(
    robot,
    targets,
    *,
    samples: int = DEFAULT_SAMPLES,
    starts: int = DEFAULT_STARTS,
    iterations: int = DEFAULT_ITERATIONS,
    seed: int = DEFAULT_SEED,
    cache: bool = True,
    directory: str | Path | None = None,
) -> Reference:
    """The best achievable solution for each target ``(N, 3)`` [m], from the disk cache if there."""
    targets = np.ascontiguousarray(np.atleast_2d(np.asarray(targets, dtype=np.float64)))
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise InvalidParameterError(f"targets have shape {targets.shape}; expected (N, 3) in metres")
    if not np.all(np.isfinite(targets)):
        raise InvalidParameterError("targets contain a non-finite value")
    if samples < 1 or starts < 1 or iterations < 0:
        raise InvalidParameterError(
            f"need samples >= 1, starts >= 1, iterations >= 0; got {samples}, {starts}, {iterations}"
        )
    path = None
    if cache:
        folder = Path(directory) if directory is not None else cache_dir()
        path = folder / f"{robot.name}-{_key(robot, targets, samples, starts, iterations, seed)}.npz"
        loaded = _load(path, targets, robot.n)
        if loaded is not None:
            return loaded
    result = compute_reference(robot, targets, samples=samples, starts=starts, iterations=iterations, seed=seed)
    if path is not None:
        _save(path, result)
    return result


def _load(path: Path, targets: np.ndarray, n: int) -> Reference | None:
    try:
        with np.load(path) as data:
            ref = Reference(
                targets=data["targets"],
                error=data["error"],
                q=data["q"],
                position=data["position"],
                sample_error=data["sample_error"],
            )
    except FileNotFoundError:
        return None
    except Exception as exc:  # a corrupt or foreign file: recompute and overwrite it
        log.warning("ignoring unreadable reference cache %s: %s", path, exc)
        return None
    if ref.targets.shape != targets.shape or not np.array_equal(ref.targets, targets) or ref.q.shape[1:] != (n,):
        log.warning("reference cache %s does not match its key; recomputing", path)
        return None
    return ref


def _save(path: Path, ref: Reference) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(
                    fh,
                    targets=ref.targets,
                    error=ref.error,
                    q=ref.q,
                    position=ref.position,
                    sample_error=ref.sample_error,
                )
            os.replace(tmp, path)  # atomic: readers see the old file or the whole new one
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:  # a read-only cache must not break a report
        log.warning("could not write the reference cache %s: %s", path, exc)


# ---- the computation ----------------------------------------------------------------------------
def dense_samples(robot, samples: int = DEFAULT_SAMPLES, seed: int = DEFAULT_SEED) -> np.ndarray:
    """Joint vectors ``(M, n)`` within limits: a grid (corners of the limit box included) plus uniform."""
    n = robot.n
    per_axis = max(2, int(round(min(20_000, samples // 3) ** (1.0 / n))))
    grid = np.stack(
        np.meshgrid(
            *[np.linspace(lo, hi, per_axis) for lo, hi in zip(robot.lower, robot.upper, strict=True)], indexing="ij"
        ),
        axis=-1,
    ).reshape(-1, n)
    rng = np.random.default_rng(seed)
    return np.concatenate([grid, rng.uniform(robot.lower, robot.upper, size=(samples, n))])


def _nearest(points: np.ndarray, targets: np.ndarray, k: int, chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(N, k)`` of the ``k`` nearest points to each target and the nearest distance ``(N,)``."""
    k = min(k, points.shape[0])
    idx = np.empty((targets.shape[0], k), dtype=np.int64)
    best = np.empty(targets.shape[0])
    p2 = np.einsum("ij,ij->i", points, points)
    for s in range(0, targets.shape[0], chunk):
        t = targets[s : s + chunk]
        d2 = p2[None, :] - 2.0 * t @ points.T + np.einsum("ij,ij->i", t, t)[:, None]
        part = np.argpartition(d2, k - 1, axis=1)[:, :k]
        idx[s : s + chunk] = part
        # exact distances for the nearest (the expansion above loses digits far from the origin)
        exact = np.linalg.norm(points[part] - t[:, None, :], axis=2)
        best[s : s + chunk] = exact.min(axis=1)
    return idx, best


def bounded_lm(
    robot, q0: np.ndarray, targets: np.ndarray, iterations: int = DEFAULT_ITERATIONS, tol: float = 1e-13,
    clear=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Projected LM from starts ``q0`` ``(B, n)`` towards ``targets`` ``(B, 3)``: ``(q (B, n), error (B,))``.

    Monotone: each start's error never increases. Starts drop out once converged or stalled. ``clear``
    (``(B, n) -> (B,)`` bool, e.g. outside every keep-out zone): a step to a configuration it refuses is
    rejected like a step that does not lower the error.
    """
    lower, upper = robot.lower, robot.upper
    n = robot.n
    q = np.clip(np.array(q0, dtype=float), lower, upper)
    p, jac = robot.position_jacobian_batch(q)
    r = targets - p
    f = np.einsum("ij,ij->i", r, r)
    lam = np.full(q.shape[0], 1e-3)
    stall = np.zeros(q.shape[0], dtype=np.int64)
    active = np.flatnonzero(f > tol**2)
    eye = np.eye(n)
    edge = 1e-12 * np.maximum(upper - lower, 1.0)
    for _ in range(iterations):
        if active.size == 0:
            break
        qa, ja, ra = q[active], jac[active], r[active]
        grad = np.einsum("bkj,bk->bj", ja, ra)  # -d(0.5 f)/dq: the descent direction
        frozen = ((qa <= lower + edge) & (grad < 0)) | ((qa >= upper - edge) & (grad > 0))
        free = ~frozen
        jf = ja * free[:, None, :]
        jtj = np.einsum("bki,bkj->bij", jf, jf)
        diag = np.einsum("bii->bi", jtj)
        # Marquardt scaling (damping proportional to the diagonal) makes it unit-free across
        # revolute [rad] and prismatic [m] joints; frozen joints get an identity row so dq = 0.
        damp = lam[active, None] * (diag + 1e-9 * (diag.max(axis=1, keepdims=True) + 1e-12))
        a = jtj + (damp * free + frozen)[:, :, None] * eye
        rhs = grad * free
        dq = np.linalg.solve(a, rhs[..., None])[..., 0]
        trial = np.clip(qa + dq, lower, upper)
        p_t, j_t = robot.position_jacobian_batch(trial)
        r_t = targets[active] - p_t
        f_t = np.einsum("ij,ij->i", r_t, r_t)
        fa = f[active]
        better = f_t < fa
        if clear is not None and better.any():
            better[better] = clear(trial[better])
        gain = np.where(better, (fa - f_t) / np.maximum(fa, 1e-300), 0.0)
        acc = active[better]
        q[acc], jac[acc], r[acc], f[acc] = trial[better], j_t[better], r_t[better], f_t[better]
        lam[active] = np.where(better, np.maximum(lam[active] / 3.0, 1e-9), lam[active] * 4.0)
        # stalled: relative gain tiny for several steps, or damping so large the step is nil
        stall[active] = np.where(gain > 1e-10, 0, stall[active] + 1)
        keep = (f[active] > tol**2) & (stall[active] < 8) & (lam[active] < 1e12)
        active = active[keep]
    return q, np.sqrt(f)


def compute_reference(
    robot,
    targets,
    *,
    samples: int = DEFAULT_SAMPLES,
    starts: int = DEFAULT_STARTS,
    iterations: int = DEFAULT_ITERATIONS,
    seed: int = DEFAULT_SEED,
) -> Reference:
    """The reference without the cache (see the module docstring for the algorithm)."""
    targets = np.array(np.atleast_2d(targets), dtype=float)  # a copy: it is frozen below
    n_t = targets.shape[0]
    qs = dense_samples(robot, samples, seed)
    clear = None
    if robot.keepout:
        def clear(q):
            return robot.keepout.penetration_batch(q) == 0.0

        qs = qs[clear(qs)]
    pts = robot.fk_batch(qs)
    # Many nearby samples lie in the same basin (a redundant wrist repeats each point), so screen a
    # wide pool of the nearest samples with a few cheap LM steps and refine only the best of them.
    pool, sample_error = _nearest(pts, targets, POOL_FACTOR * starts)
    k_pool = pool.shape[1]
    q_pool, err_pool = bounded_lm(robot, qs[pool.reshape(-1)], np.repeat(targets, k_pool, axis=0), SCREEN_ITERATIONS,
                                  clear=clear)
    k = min(starts, k_pool)
    keep = np.argsort(err_pool.reshape(n_t, k_pool), axis=1, kind="stable")[:, :k]
    q0 = q_pool.reshape(n_t, k_pool, robot.n)[np.arange(n_t)[:, None], keep].reshape(-1, robot.n)
    q, err = bounded_lm(robot, q0, np.repeat(targets, k, axis=0), iterations, clear=clear)
    err = err.reshape(n_t, k)
    pick = np.argmin(err, axis=1)
    q_best = q.reshape(n_t, k, robot.n)[np.arange(n_t), pick]
    idx = pool
    position = robot.fk_batch(q_best)
    error = np.linalg.norm(targets - position, axis=1)
    # LM only accepts improvements, so error <= sample_error up to round-off; make it exact
    worse = error > sample_error
    if np.any(worse):
        near = idx[np.arange(n_t), np.argmin(np.linalg.norm(pts[idx] - targets[:, None], axis=2), axis=1)]
        q_best[worse], position[worse] = qs[near[worse]], pts[near[worse]]
        error = np.linalg.norm(targets - position, axis=1)
    for arr in (targets, error, q_best, position, sample_error):
        arr.setflags(write=False)
    return Reference(targets=targets, error=error, q=q_best, position=position, sample_error=sample_error)
