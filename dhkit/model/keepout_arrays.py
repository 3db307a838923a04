"""One robot's capsules and zones packed as the compiled keep-out core takes them (:mod:`dhkit.model.keepout_core`),
and the core's warm-up.

:class:`Packed` holds plain writable float64 / int64 / bool arrays (numba compiles one version per array type,
and a read-only array is another type: so every robot, and every caller, uses the same compiled versions);
:func:`writable` makes a caller's array that type, copying only where needed. :func:`warm_up` compiles (or
loads from numba's cache) every kernel on tiny inputs, so that a controller's first tick never pays for it
(``Controller.warm_up`` runs it before a server listens); a numba cache that cannot be used costs a compile in
memory, never an error.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from dhkit.model import keepout_core as core

log = logging.getLogger(__name__)


def _f(a, shape=None) -> np.ndarray:
    out = np.array(a, dtype=np.float64, order="C")  # a writable copy: one compiled version for all callers
    return out.reshape(shape) if shape is not None else out


def _i(a) -> np.ndarray:
    return np.array(a, dtype=np.int64, order="C")


def writable(a, shape=None) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array (``shape``: reshaped), a copy only where needed."""
    out = np.asarray(a, dtype=np.float64)
    if shape is not None:
        out = out.reshape(shape)
    if not (out.flags.c_contiguous and out.flags.writeable):
        out = np.array(out, order="C")
    return out


@dataclass(frozen=True)
class PackedZones:
    """Zones as arrays ``(Z, ...)``: kind, center, axes (columns: the zone's x, y, z), ``ext`` (a box's half
    size; a cylinder's radius and half length), normal (a half-space's), applies."""

    kind: np.ndarray
    center: np.ndarray
    axes: np.ndarray
    ext: np.ndarray
    normal: np.ndarray
    applies: np.ndarray

    @classmethod
    def of(cls, zones) -> PackedZones:
        ext = []
        for z in zones:
            if z.type == "box":
                ext.append(0.5 * np.asarray(z.size, dtype=float))
            elif z.type == "cylinder":
                ext.append([z.radius, 0.5 * z.length, 0.0])
            else:
                ext.append([0.0, 0.0, 0.0])
        n = len(zones)
        return cls(_i([core.KINDS[z.type] for z in zones]), _f([z.center for z in zones], (n, 3)),
                   _f([z.axes for z in zones], (n, 3, 3)), _f(ext, (n, 3)), _f([z.normal for z in zones], (n, 3)),
                   _i([core.APPLIES[z.applies] for z in zones]))

    @property
    def args(self) -> tuple:
        return self.kind, self.center, self.axes, self.ext, self.normal, self.applies


def _plan(chain) -> tuple:
    plan = chain.link_plan
    return (_f(chain.consts), np.array(chain.revolute, dtype=np.bool_), _f(chain.base), _i(plan.frame),
            _f(plan.local, (-1, 3)), _i(plan.minus_q))


@dataclass(frozen=True)
class Packed:
    """One robot's capsules as the kernels take them: the arm's chain and plan, the indices of its checked
    segments, the sub-chain's (empty arrays without one), how it hangs, the hook; ``radii`` and ``arm`` (C,)
    with the sub-chain, ``arm_radii`` the arm's alone; the zones."""

    chain_args: tuple
    sub_after: np.ndarray  # (m, 4, 4): the sub-chain's D-H frames after its joints' (joint_levers)
    n_sub: int  # the sub-chain's joints (0: none)
    radii: np.ndarray
    arm: np.ndarray
    n_arm: int  # the arm's capsules
    zones: PackedZones

    @classmethod
    def of(cls, robot, geometry, zones) -> Packed:
        arm = _plan(robot)
        seg = _i(np.flatnonzero(geometry.arm_checked))
        sub = robot.end_effector
        if sub is not None:
            sub_args = _plan(sub)
            attach = -1 if sub.attach == "tool" else robot.joint_names.index(sub.attach)
            after = _f(robot.frame_after[attach]) if attach >= 0 else _f(np.eye(4))
            world = sub.orientation == "world"
            radii = np.concatenate([geometry.arm_radii[seg], geometry.sub_radii, [geometry.hook_radius]])
        else:
            sub_args = (_f(np.zeros((1, 4, 4))), np.zeros(0, dtype=np.bool_), _f(np.eye(4)), _i([-1]),
                        _f(np.zeros((1, 3))), _i([-1]))
            attach, after, world = -1, _f(np.eye(4)), False
            radii = geometry.arm_radii[seg]
        chain_args = arm + (seg,) + sub_args + (int(attach), after, bool(world), _f(robot.base[:3, :3]),
                                                _f(robot.base[:3, 2]), float(geometry.hook_radius))
        flags = np.arange(len(radii)) < len(seg)
        sub_after = _f(sub.frame_after) if sub is not None else _f(np.zeros((0, 4, 4)))
        return cls(chain_args, sub_after, 0 if sub is None else sub.n, _f(radii), flags.astype(np.bool_), len(seg),
                   PackedZones.of(zones))

    def capsules(self, with_sub: bool) -> tuple[np.ndarray, np.ndarray]:
        """``(radii, arm)`` ``(C,)`` of the capsules checked with or without the sub-chain (views: not to write)."""
        return (self.radii, self.arm) if with_sub else (self.radii[:self.n_arm], self.arm[:self.n_arm])

    def sub_rows(self, qs: np.ndarray, q_sub) -> tuple[np.ndarray, bool]:
        """``(q_subs (N, m), with_sub)``: the sub-chain's joints per row (a zero-width array without them)."""
        if q_sub is None or self.n_sub == 0:
            return np.zeros((qs.shape[0], 0)), False
        return writable(np.broadcast_to(np.asarray(q_sub, dtype=float), (qs.shape[0], self.n_sub))), True


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel now, on tiny inputs of the types the checks use:
    the seconds it took (0 when already done in this process).

    A cache that cannot be read or written (a half-written or foreign file, a full or read-only disk) is
    flushed where possible and left out: the kernels compile in memory for this process."""
    entries = (core.capsules, core.distances, core.zone_checks, core.signed_distances, core.segment_minima,
               core.joint_levers)
    if all(getattr(k, "signatures", True) for k in entries):  # (NUMBA_DISABLE_JIT: plain functions)
        return 0.0
    start = time.perf_counter()
    try:
        _run_tiny()
    except Exception as exc:  # numba's cache raised (a bad index or data file, an OSError writing it)
        log.warning("numba's cache of the keep-out geometry is unusable (%s: %s); compiling without it",
                    type(exc).__name__, exc)
        for k in core.dispatchers():
            try:
                k._cache.flush()
            except Exception:  # noqa: BLE001 - a cache that cannot even be emptied is left out all the same
                pass
            k._cache.disable()
        _run_tiny()
    took = time.perf_counter() - start
    log.debug("keep-out geometry compiled in %.2f s", took)
    return took


def _run_tiny() -> None:
    from types import SimpleNamespace

    box = SimpleNamespace(type="box", center=np.zeros(3), axes=np.eye(3), size=np.ones(3), radius=0.0,
                          length=0.0, normal=np.array([0.0, 0.0, 1.0]), applies="all")
    zones = PackedZones.of([box])
    one = np.zeros((1, 3))
    core.signed_distances(*zones.args[:5], 0, one, np.empty(1))
    core.segment_minima(*zones.args[:5], 0, one, np.ones((1, 3)), np.empty(1))
    core.distances(*zones.args, one[:, None], np.ones((1, 1, 3)), np.ones(1), np.ones(1, dtype=np.bool_), True, 0.0,
              np.empty((1, 1, 1)))
    chain = (_f(np.eye(4)[None].repeat(2, axis=0)), np.ones(1, dtype=np.bool_), _f(np.eye(4)), _i([-1, 0]),
             _f(np.zeros((2, 3))), _i([-1, -1]), _i([0]))
    args = chain + chain[:6] + (-1, _f(np.eye(4)), True, _f(np.eye(3)), _f(np.array([0.0, 0.0, 1.0])), 0.1, True,
                                np.zeros((1, 1)), np.zeros((1, 1)))
    core.capsules(*args, np.empty((1, 3, 3)), np.empty((1, 3, 3)))
    core.zone_checks(*args, *zones.args, np.ones(3), np.array([True, False, False]), True, True, 0.0,
                     np.empty((1, 1)))
    core.joint_levers(*args[:20], _f(np.eye(4)[None]), args[20][0], args[21][0], np.empty(1))


__all__ = ["Packed", "PackedZones", "warm_up", "writable"]
