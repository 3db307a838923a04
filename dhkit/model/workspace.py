"""The reachable workspace's bounding box, and the normalisation the GA's cost uses.

Computing a box takes 0.1 to 0.4 s per arm (60 000 FK samples, then each face pushed out by a bounded
ascent), so ``dhkit robots`` would spend seconds on eleven arms at every call. The result is kept on disk:
``$DHKIT_CACHE_DIR/workspace/`` (default ``~/.cache/dhkit/workspace/``), one small JSON file per key.
The key is the robot's (:func:`dhkit.model.fingerprint.robot_key`: D-H rows, limits, base, tool and
the rest of the file's robot), the sampling settings and :data:`ALGORITHM_VERSION`. A file that
cannot be read or written is recomputed, never an error.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dhkit.model.fingerprint import robot_key

DEFAULT_SAMPLES = 60_000
DEFAULT_SEED = 0
ALGORITHM_VERSION = 1  # bump when compute_workspace() gives another box for the same arm and settings

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box of the reachable tool points, in the world frame [m].

    ``scale`` is the box diagonal: the GA normalises positions by it, so its cost of 0.01 is 1 % of
    the workspace's size whatever the robot (17 mm on a 1.7 m box, 0.6 m on a 60 m crane).
    """

    lower: np.ndarray  # (3,)
    upper: np.ndarray  # (3,)
    reach: float  # max distance of a reachable tool point from the base origin [m]

    @property
    def center(self) -> np.ndarray:
        return 0.5 * (self.lower + self.upper)

    @property
    def extent(self) -> np.ndarray:
        return self.upper - self.lower

    @property
    def scale(self) -> float:
        return float(np.linalg.norm(self.extent))

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """World positions ``(..., 3)`` to the unit-diagonal box (lower corner at 0)."""
        return (np.asarray(x, dtype=float) - self.lower) / self.scale

    def grid(self, n: int = 8) -> np.ndarray:
        """``n**3`` equally spaced targets ``(n**3, 3)``, corners included, x slowest."""
        axes = [np.linspace(lo, hi, n) for lo, hi in zip(self.lower, self.upper)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def snake_order(n: int) -> np.ndarray:
    """Indices into :meth:`Workspace.grid` ``(n**3,)`` visiting neighbours only: a 3D boustrophedon.

    Consecutive targets are one grid step apart, so a warm start follows a path (grid and bench reports,
    studies). x is the slowest axis, as in ``grid``; y and z reverse direction on every pass.
    """
    order = []
    flip_j = flip_k = False
    for i in range(n):
        for j in reversed(range(n)) if flip_j else range(n):
            for k in reversed(range(n)) if flip_k else range(n):
                order.append((i * n + j) * n + k)
            flip_k = not flip_k
        flip_j = not flip_j
    return np.array(order, dtype=np.int64)


def _refine_extremes(chain, seeds: np.ndarray, direction: np.ndarray, iters: int = 80) -> np.ndarray:
    """Projected gradient ascent of ``direction · p(q)`` within limits; returns the best values found."""
    q = seeds.copy()
    step = np.full(q.shape[0], 0.1)
    span = np.maximum(chain.upper - chain.lower, 1e-9)
    p, jac = chain.position_jacobian_batch(q)
    value = p @ direction
    for _ in range(iters):
        grad = np.einsum("k,nkj->nj", direction, jac) * span  # scaled so every joint moves alike
        norm = np.linalg.norm(grad, axis=1, keepdims=True) + 1e-15
        trial = np.clip(q + step[:, None] * span * grad / norm, chain.lower, chain.upper)
        p_t, jac_t = chain.position_jacobian_batch(trial)
        v_t = p_t @ direction
        better = v_t > value
        q[better], value[better], jac[better] = trial[better], v_t[better], jac_t[better]
        step = np.where(better, step * 1.5, step * 0.5)
    return value


def cache_dir() -> Path:
    """Where boxes are cached: ``$DHKIT_CACHE_DIR/workspace`` or ``~/.cache/dhkit/workspace``."""
    root = os.environ.get("DHKIT_CACHE_DIR") or str(Path.home() / ".cache" / "dhkit")
    return Path(root).expanduser() / "workspace"


def compute_workspace(robot, samples: int = DEFAULT_SAMPLES, seed: int = DEFAULT_SEED, *,
                      cache: bool = True) -> Workspace:
    """The box of :func:`sample_workspace` of a :class:`~dhkit.model.robot.Robot`, from the disk cache
    when it is there (see the module's note)."""
    if not cache:
        return sample_workspace(robot, samples, seed)
    key = hashlib.sha256(repr((ALGORITHM_VERSION, robot_key(robot.spec), samples, seed)).encode())
    path = cache_dir() / f"{key.hexdigest()[:32]}.json"
    cached = _load(path)
    if cached is not None:
        return cached
    ws = sample_workspace(robot, samples, seed)
    _save(path, ws)
    return ws


def _load(path: Path) -> Workspace | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        lower, upper = np.array(data["lower"], dtype=float), np.array(data["upper"], dtype=float)
        reach = float(data["reach"])
    except (OSError, ValueError, KeyError, TypeError):
        return None  # absent, or written by something else: compute it again
    if lower.shape != (3,) or upper.shape != (3,) or not (np.all(np.isfinite(lower)) and np.all(lower <= upper)):
        return None
    lower.setflags(write=False)
    upper.setflags(write=False)
    return Workspace(lower=lower, upper=upper, reach=reach)


def _save(path: Path, ws: Workspace) -> None:
    # floats as JSON round-trip exactly (repr), so a cached box equals the computed one bit for bit
    text = json.dumps({"lower": ws.lower.tolist(), "upper": ws.upper.tolist(), "reach": ws.reach,
                       "algorithm": ALGORITHM_VERSION})
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)  # atomic: a process reading at the same time sees the whole file or none
    except OSError as exc:
        log.debug("workspace cache %s not written: %s", path, exc)
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


def sample_workspace(chain, samples: int = DEFAULT_SAMPLES, seed: int = DEFAULT_SEED) -> Workspace:
    """Seeded sampling within the limits, then each box face pushed out by a bounded ascent."""
    rng = np.random.default_rng(seed)
    n = chain.n
    per_axis = max(2, int(round(min(4000, samples // 4) ** (1.0 / n))))
    grid = np.stack(np.meshgrid(*[np.linspace(lo, hi, per_axis) for lo, hi in zip(chain.lower, chain.upper)],
                                indexing="ij"), axis=-1).reshape(-1, n)
    qs = np.concatenate([grid, rng.uniform(chain.lower, chain.upper, size=(samples, n))])
    pts = chain.fk_batch(qs)
    lower, upper = pts.min(axis=0), pts.max(axis=0)
    for axis in range(3):
        for sign in (1.0, -1.0):
            direction = np.zeros(3)
            direction[axis] = sign
            best = np.argsort(-(pts @ direction))[:12]
            value = _refine_extremes(chain, qs[best], direction).max()
            if sign > 0:
                upper[axis] = max(upper[axis], value)
            else:
                lower[axis] = min(lower[axis], -value)
    reach = float(np.linalg.norm(pts - chain.base[:3, 3], axis=1).max())
    lower.setflags(write=False)
    upper.setflags(write=False)
    return Workspace(lower=lower, upper=upper, reach=reach)
