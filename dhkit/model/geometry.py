"""The robot's link geometry: the D-H link plan, its capsules, and their keep-out checks against the zones.

Everything is in the robot's **base frame** (the frame :meth:`Robot.fk` answers in), SI units. This module
sits below :mod:`dhkit.model.robot` (a robot's ``link_plan`` and ``keepout`` are built here): it takes a
robot or chain as an argument and never imports it.

The robot is a set of **capsules**: one per segment of the D-H stick figure (:class:`LinkPlan`, the same
segments the Meshcat view draws, with the radii of :func:`link_geometry`), plus, when the sub-chain's joints
``q_sub`` are given, the sub-chain's segments (a crane's rope) and a sphere for its hook. Segments that no
joint can move (the pedestal, drawn along the first joint's axis) are not checked: they stand where the file
puts them.

The penetration of a capsule (segment ``p0 p1``, radius ``r``) into a zone is
``max(0, r - min_t sd(p0 + t (p1 - p0)))`` with ``sd`` the zone's signed distance (negative inside). ``sd`` of
a convex set is convex, so the minimum along the segment is found by golden-section search (exact at the end
points for a half-space, where ``sd`` is linear). The capsules, distances and penetrations are computed by the
compiled core, :mod:`dhkit.model.keepout_core` (one call per batch of configurations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from dhkit.model.zones import Zone

# The radius rule (the Meshcat view draws these same capsules): a link's radius is 2.2 % of the robot's reach
# unless its joint says otherwise (<joint radius=...>); a prismatic joint's slide is 0.65 of its link's; a
# sub-chain's rope 0.12 and its other links 0.5 of the default; the hook 1.1.
LINK_RADIUS_FRACTION = 0.022
SLIDE_FRACTION = 0.65
ROPE_FRACTION = 0.12
SUB_LINK_FRACTION = 0.5
HOOK_FRACTION = 1.1


def default_link_radius(reach: float) -> float:
    """The default capsule radius [m] of a robot whose tool reaches ``reach`` [m] (the viewer's too)."""
    return LINK_RADIUS_FRACTION * float(reach)


# ---- the link geometry: a batched D-H stick figure -----------------------------------------------------


@dataclass(frozen=True)
class LinkPlan:
    """A chain's D-H stick figure as a plan: how to compute its points from the chain's frames, for a whole
    batch of configurations at once (:meth:`points`). ``chain.link_plan`` is the chain's own.

    Each constant transform ``C`` is drawn from its start frame first along that frame's z (the D-H ``d``,
    the joint axis) and then straight to C's origin (the D-H ``a``), the classic D-H drawing; a prismatic
    joint's travel is a ``"slide"`` segment drawn after the fixed part of its axis (as a telescope extends at
    its tip). Segment ``j`` joins points ``j`` and ``j + 1``; their number does not depend on q.

    Point ``k`` is ``F[frame[k]] @ local[k]`` with ``F[-1]`` the chain's base placement and ``F[i]`` joint
    i's moving frame (:meth:`Chain.joint_frames_batch`); where ``minus_q[k] >= 0`` the point's local z is
    less that prismatic joint's variable (the fixed part of a telescope, drawn before its slide).
    """

    frame: np.ndarray  # (K,) int
    local: np.ndarray  # (K, 3)
    minus_q: np.ndarray  # (K,) int, -1 = none
    kinds: tuple[str, ...]  # (K - 1,) "link" | "slide"
    owner: tuple[int, ...]  # (K - 1,) the joint whose frame carries the segment, -1 = the base

    @classmethod
    def of(cls, chain, eps: float = 1e-9) -> LinkPlan:
        """The plan of ``chain`` (a Robot or SubChain) from its factorised D-H constants."""
        frame, local, minus, kinds, owner = [-1], [np.zeros(3)], [-1], [], []

        def add(f: int, p, kind: str, m: int = -1) -> None:
            frame.append(f)
            local.append(np.asarray(p, dtype=float))
            minus.append(m)
            kinds.append(kind)
            owner.append(f)

        def constant(f: int, const: np.ndarray) -> None:
            t = const[:3, 3]
            along, across = float(t[2]), float(np.hypot(t[0], t[1]))
            if abs(along) > eps and across > eps:
                add(f, [0.0, 0.0, along], "link")
            if abs(along) > eps or across > eps:
                add(f, t, "link")

        constant(-1, np.linalg.inv(chain.base) @ chain.consts[0])
        for i in range(chain.n):
            c = chain.consts[i + 1]
            if chain.revolute[i]:
                constant(i, c)
                continue
            along = float(c[2, 3])
            if abs(along) > eps:
                add(i, [0.0, 0.0, along], "link", m=i)
            add(i, [0.0, 0.0, along], "slide")
            if float(np.hypot(c[0, 3], c[1, 3])) > eps:
                add(i, c[:3, 3], "link")
        return cls(np.array(frame), np.array(local), np.array(minus), tuple(kinds), tuple(owner))

    @property
    def n_segments(self) -> int:
        return len(self.kinds)

    def points(self, chain, qs, placement: np.ndarray | None = None) -> np.ndarray:
        """Stick-figure points ``(N, K, 3)`` [m] of ``chain`` for ``qs (N, n)``; ``placement (N, 4, 4)`` carries
        the chain (a sub-chain's attachment), else the points are in the chain's own world frame."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        frames, _ = chain.joint_frames_batch(qs)
        n_cfg = qs.shape[0]
        base = np.broadcast_to(chain.base, (n_cfg, 1, 4, 4))
        all_frames = np.concatenate([frames, base], axis=1)  # index -1 is the base
        f = all_frames[:, self.frame]  # (N, K, 4, 4)
        local = np.broadcast_to(self.local, (n_cfg,) + self.local.shape).copy()
        slid = self.minus_q >= 0
        if np.any(slid):
            local[:, slid, 2] -= qs[:, self.minus_q[slid]]
        pts = np.einsum("nkij,nkj->nki", f[..., :3, :3], local) + f[..., :3, 3]
        if placement is not None:
            pts = np.einsum("nij,nkj->nki", placement[:, :3, :3], pts) + placement[:, None, :3, 3]
        return pts


@dataclass(frozen=True)
class LinkGeometry:
    """The capsules the zones are checked against and the viewer draws (one radius per segment) [m].

    ``arm_kinds``/``arm_radii``/``arm_owner`` (S,): the arm's segments (``owner`` a joint name or
    ``"base"``); ``arm_checked`` (S,) is False for segments no joint moves. ``sub_kinds``/``sub_radii``:
    the sub-chain's segments (rope), ``hook_radius`` its hook sphere, hanging below the sub-chain's end.
    """

    default_radius: float
    arm_kinds: tuple[str, ...]
    arm_radii: np.ndarray
    arm_owner: tuple[str, ...]
    arm_checked: np.ndarray
    sub_kinds: tuple[str, ...] = ()
    sub_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hook_radius: float = 0.0

    @property
    def smallest_radius(self) -> float:
        radii = [r for r, c in zip(self.arm_radii, self.arm_checked) if c] + list(self.sub_radii)
        if self.sub_kinds:
            radii.append(self.hook_radius)
        return float(min(radii)) if radii else self.default_radius


def link_geometry(robot) -> LinkGeometry:
    """The robot's capsules: the default radius rule, the file's ``<joint radius>`` overrides."""
    default = default_link_radius(float(robot.workspace.reach))
    overrides = dict(getattr(robot.spec, "link_radii", ()))
    plan = robot.link_plan
    names = [("base" if o < 0 else robot.joints[o].name) for o in plan.owner]
    radii = []
    for kind, name in zip(plan.kinds, names):
        r = overrides.get(name, default)
        radii.append(r if kind == "link" else SLIDE_FRACTION * r)
    # segments no joint moves: the same end points at home and at seeded random configurations
    rng = np.random.default_rng(0)
    lo, hi = robot.lower, robot.upper
    qs = np.vstack([robot.home, lo + (hi - lo) * rng.random((6, robot.n))])
    pts = plan.points(robot, qs)
    still = np.all(np.linalg.norm(pts - pts[:1], axis=-1) < 1e-9 * max(1.0, default), axis=0)  # (K,)
    checked = ~(still[:-1] & still[1:])
    sub_kinds: tuple[str, ...] = ()
    sub_radii = np.zeros(0)
    hook = 0.0
    if robot.end_effector is not None:
        sub = robot.end_effector
        sub_plan = sub.link_plan
        sub_kinds = sub_plan.kinds
        sub_radii = np.array([
            overrides.get(sub.joints[o].name if o >= 0 else "", None)
            or (ROPE_FRACTION if k == "slide" else SUB_LINK_FRACTION) * default
            for k, o in zip(sub_plan.kinds, sub_plan.owner)
        ])
        hook = HOOK_FRACTION * default
    return LinkGeometry(default_radius=default, arm_kinds=plan.kinds, arm_radii=np.array(radii),
                        arm_owner=tuple(names), arm_checked=checked, sub_kinds=sub_kinds, sub_radii=sub_radii,
                        hook_radius=hook)


# ---- the zones of one robot -------------------------------------------------------------------------------


class KeepOut:
    """The zones of one robot and the checks against its capsules (``robot.keepout``).

    Falsy when there are no zones. Every method takes the arm's joints and, optionally, the sub-chain's
    ``q_sub``: with ``q_sub`` the rope and hook are checked too, without it the arm only.
    """

    def __init__(self, robot, zones: tuple[Zone, ...]):
        self.robot = robot
        self.zones = tuple(zones)
        self._geometry: LinkGeometry | None = None
        self._core = None  # the compiled core's packed arrays (built on first use)
        self._kernels = self._writable = None

    def __bool__(self) -> bool:
        return bool(self.zones)

    def __len__(self) -> int:
        return len(self.zones)

    def __repr__(self) -> str:
        return f"KeepOut({', '.join(z.name for z in self.zones) or 'no zones'})"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(z.name for z in self.zones)

    @property
    def geometry(self) -> LinkGeometry:
        if self._geometry is None:
            self._geometry = link_geometry(self.robot)
        return self._geometry

    @property
    def _packed(self):
        """The capsules and zones as the compiled core takes them (:class:`~dhkit.model.keepout_arrays.Packed`),
        built on first use, when the core is compiled (or loaded from numba's cache) too."""
        if self._core is None:
            from dhkit.model import keepout_arrays, keepout_core

            keepout_arrays.warm_up()
            self._core = keepout_arrays.Packed.of(self.robot, self.geometry, self.zones)
            # the modules, held here: an import statement per call costs more than a small check
            self._kernels, self._writable = keepout_core, keepout_arrays.writable
        return self._core

    def warm_up(self) -> None:
        """Compile the checks now (a controller calls this before its first tick), not on first use."""
        if self.zones:
            self.penetration_batch(self.robot.home, None)

    def _rows(self, qs, q_sub):
        """``(packed, qs (N, n), q_subs (N, m), with_sub, radii (C,), arm (C,))`` as the kernels take them."""
        pk = self._packed
        qs = self._writable(np.atleast_2d(np.asarray(qs, dtype=float)))
        q_subs, with_sub = pk.sub_rows(qs, q_sub)
        radii, arm = pk.capsules(with_sub)
        return pk, qs, q_subs, with_sub, radii, arm

    # -- capsules
    def capsules(self, qs, q_sub=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(p0, p1, radius, arm)``: the checked capsules ``(N, C, 3), (N, C, 3), (C,)`` for ``qs (N, n)``;
        ``arm (C,)`` is True for the arm's (False for the sub-chain's and the hook).

        With ``q_sub`` (``(m,)`` or ``(N, m)``) the sub-chain's segments and the hook (a capsule of length
        zero, i.e. a sphere) follow the arm's.
        """
        pk, qs, q_subs, with_sub, radii, arm = self._rows(qs, q_sub)
        p0, p1 = np.empty((qs.shape[0], len(radii), 3)), np.empty((qs.shape[0], len(radii), 3))
        self._kernels.capsules(*pk.chain_args, with_sub, qs, q_subs, p0, p1)
        return p0, p1, radii.copy(), arm.copy()

    def _distances(self, p0: np.ndarray, p1: np.ndarray, radii: np.ndarray, arm: np.ndarray,
                   cutoff: float | None = None):
        """``(N, C, Z)``: signed distance of each capsule's surface to each zone (negative = penetrating).

        With ``cutoff``, pairs whose distance is certainly above it are left at an upper bound (> cutoff):
        ``sd`` is 1-Lipschitz, so ``sd(mid) - half length`` bounds the segment from below."""
        pk, w = self._packed, self._writable
        out = np.empty(p0.shape[:2] + (len(self.zones),))
        self._kernels.distances(*pk.zones.args, w(p0), w(p1), w(radii), np.require(arm, np.bool_, ("C", "W")),
                                cutoff is not None, 0.0 if cutoff is None else float(cutoff), out)
        return out

    def _zone_penetration(self, qs, q_sub, margin: float) -> np.ndarray:
        """``(N, Z)`` [m] >= 0: per configuration and zone, the capsules' penetration depths summed."""
        pk, qs, q_subs, with_sub, radii, arm = self._rows(qs, q_sub)
        out = np.empty((qs.shape[0], len(self.zones)))
        self._kernels.zone_checks(*pk.chain_args, with_sub, qs, q_subs, *pk.zones.args,
                                  radii + float(margin) if margin else radii, arm, True, True, 0.0, out)
        return out

    def joint_levers(self, q, q_sub=None) -> np.ndarray:
        """``(n,)`` [m] for one configuration: each arm joint's distance from its axis to the farthest origin of
        the robot's frames (its joints and tool; with ``q_sub`` the sub-chain's frames too, those of
        :meth:`SubChain.pose`); 0 for a prismatic joint."""
        pk = self._packed
        q = self._writable(np.asarray(q, dtype=float), (-1,))
        with_sub = q_sub is not None and pk.n_sub > 0
        sub = self._writable(np.asarray(q_sub, dtype=float), (-1,)) if with_sub else np.zeros(0)
        levers = np.empty(q.shape[0])
        self._kernels.joint_levers(*pk.chain_args, with_sub, pk.sub_after, q, sub, levers)
        return levers

    # -- the API the solvers and the controller use
    def penetration_batch(self, qs, q_sub=None, margin: float = 0.0) -> np.ndarray:
        """``(N,)`` [m] >= 0: the penetration depths of every capsule into every zone, summed (0 = free).

        ``margin`` [m] inflates the capsules (a clearance to keep)."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        if not self.zones:
            return np.zeros(qs.shape[0])
        return self._zone_penetration(qs, q_sub, margin).sum(axis=1)

    def clearance(self, q, q_sub=None) -> float:
        """Signed distance [m] from the robot's capsules to the nearest zone (negative: inside; inf: no zones)."""
        if not self.zones:
            return math.inf
        p0, p1, radii, arm = self.capsules(np.asarray(q, dtype=float)[None], q_sub)
        return float(self._distances(p0, p1, radii, arm).min())

    def clearances(self, q, q_sub=None, cutoff: float | None = None) -> dict[str, float]:
        """Per zone: the signed distance [m] of the robot's capsules to it. With ``cutoff`` [m], a distance
        certainly above it may be an upper bound (still above it): the exact search runs only near the zones."""
        if not self.zones:
            return {}
        pk, qs, q_subs, with_sub, radii, arm = self._rows(np.asarray(q, dtype=float)[None], q_sub)
        out = np.empty((1, len(self.zones)))
        self._kernels.zone_checks(*pk.chain_args, with_sub, qs, q_subs, *pk.zones.args, radii, arm, False,
                                  cutoff is not None, 0.0 if cutoff is None else float(cutoff), out)
        d = out[0]
        return {z.name: float(v) for z, v in zip(self.zones, d)}

    def hits(self, q, q_sub=None, margin: float = 0.0) -> tuple[str, ...]:
        """The names of the zones the robot penetrates (in file order)."""
        if not self.zones:
            return ()
        inside = self._zone_penetration(np.asarray(q, dtype=float)[None], q_sub, margin)[0] > 0.0
        return tuple(z.name for z, hit in zip(self.zones, inside) if hit)

    @cached_property
    def max_step(self) -> float:
        """The largest Cartesian motion [m] of any point of the robot allowed between two samples of a joint
        motion: a quarter of the smaller of the thinnest zone and the thinnest capsule. Between two clear
        samples a capsule then penetrates at most half of it (its points are within that of both samples)."""
        thin = min([z.thickness for z in self.zones] + [self.geometry.smallest_radius])
        return 0.25 * thin

    @cached_property
    def lever(self) -> float:
        """An upper bound [m] of the distance from any joint axis to any point of the robot's capsules: the
        whole chain's length at full extension, the sub-chain's, the hook and the largest radius."""
        robot = self.robot
        total = 0.0
        for chain in (robot,) + ((robot.end_effector,) if robot.end_effector is not None else ()):
            consts = chain.consts[1:] if chain is robot else chain.consts  # the arm's base offset is before every axis
            total += float(np.linalg.norm(consts[:, :3, 3], axis=1).sum())
            travel = np.where(chain.revolute, 0.0, np.maximum(np.abs(chain.lower), np.abs(chain.upper)))
            total += float(travel.sum())
        geo = self.geometry
        radii = list(geo.arm_radii) + list(geo.sub_radii) + [2.0 * geo.hook_radius]
        return total + max(radii)

    def samples_for(self, q0, q1, q_sub0=None, q_sub1=None) -> int:
        """How many equal steps the straight joint motion ``q0 -> q1`` needs so that no point of the robot
        moves more than :attr:`max_step` in one: ``sum |dq_i| * lever`` (revolute) ``+ sum |dq_i|``
        (prismatic), the sub-chain's joints alike, divided by ``max_step``."""
        robot = self.robot
        dq = np.abs(np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float))
        bound = float(np.sum(np.where(robot.revolute, dq * self.lever, dq)))
        if q_sub0 is not None and q_sub1 is not None and robot.end_effector is not None:
            sub = robot.end_effector
            ds = np.abs(np.asarray(q_sub1, dtype=float) - np.asarray(q_sub0, dtype=float))
            bound += float(np.sum(np.where(sub.revolute, ds * self.lever, ds)))
        return max(1, int(math.ceil(bound / self.max_step)))

    def path_penetration(self, q0, q1, q_sub0=None, q_sub1=None, margin: float = 0.0):
        """``(s (K,), penetration (K,), per-zone (K, Z))`` along the straight joint motion, ``s`` from 0 to 1
        in :meth:`samples_for` steps (at most 200 000 samples)."""
        q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
        k = min(self.samples_for(q0, q1, q_sub0, q_sub1), 200_000)
        s = np.linspace(0.0, 1.0, k + 1)
        qs = q0 + s[:, None] * (q1 - q0)
        qsub = None
        if q_sub0 is not None and q_sub1 is not None and self.robot.end_effector is not None:
            a, b = np.asarray(q_sub0, dtype=float), np.asarray(q_sub1, dtype=float)
            qsub = a + s[:, None] * (b - a)
        per_zone = self._zone_penetration(qs, qsub, margin)
        return s, per_zone.sum(axis=1), per_zone

    def segment_hit(self, q0, q1, q_sub0=None, q_sub1=None, margin: float = 0.0) -> tuple[float, str] | None:
        """The first contact along the straight joint motion ``q0 -> q1``: ``(s in [0, 1], zone name)``, or
        None when the whole motion is clear. Sampled by :meth:`samples_for` (no point of the robot moves more
        than :attr:`max_step` between samples). A start already inside counts as contact at ``s = 0``."""
        if not self.zones:
            return None
        s, _, per_zone = self.path_penetration(q0, q1, q_sub0, q_sub1, margin)
        hit = np.flatnonzero(per_zone.sum(axis=1) > 0.0)
        if hit.size == 0:
            return None
        k = int(hit[0])
        return float(s[k]), self.zones[int(np.argmax(per_zone[k]))].name


__all__ = ["KeepOut", "LinkGeometry", "LinkPlan", "default_link_radius", "link_geometry"]
