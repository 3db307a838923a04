"""The compiled keep-out geometry (dhkit.model.keepout_core) against the numpy implementation it replaced, kept
here as the reference: signed distances, capsules, distances, penetrations, clearances, hits, path_penetration
and segment_hit agree to 1e-9 m on random configurations of every shipped robot, each with its own zones and
added ones of every kind (box, cylinder, half-space; turned axes; applies all, arm, hook); the golden-section
minimum is within its stated tolerance of dense sampling; warmed kernels never compile again on a tick."""

from __future__ import annotations

import math
import subprocess
import sys
import zlib

import numpy as np
import pytest

import dhkit
from dhkit.model import keepout_arrays, keepout_core
from dhkit.model.geometry import KeepOut
from dhkit.model.robot import shipped_robots
from dhkit.model.zones import Zone

TOL = 1e-9  # [m]
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


# ---- the reference: the numpy implementation the compiled core replaced (dhkit before the core) -----------------


def ref_signed_distance(zone: Zone, points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if zone.type == "halfspace":
        return (p - zone.center) @ zone.normal
    local = (p - zone.center) @ zone.axes
    if zone.type == "box":
        d = np.abs(local) - 0.5 * zone.size
    else:
        d = np.stack([np.hypot(local[..., 0], local[..., 1]) - zone.radius,
                      np.abs(local[..., 2]) - 0.5 * zone.length], axis=-1)
    outside = np.sqrt(np.sum(np.maximum(d, 0.0) ** 2, axis=-1))
    return outside + np.minimum(d.max(axis=-1), 0.0)


def ref_segment_min(zone, p0, axis):
    a, b = np.zeros(p0.shape[0]), np.ones(p0.shape[0])
    c, d = b - GOLDEN * (b - a), a + GOLDEN * (b - a)
    fc = ref_signed_distance(zone, p0 + c[:, None] * axis)
    fd = ref_signed_distance(zone, p0 + d[:, None] * axis)
    for _ in range(32):
        left = fc < fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        new_t = np.where(left, b - GOLDEN * (b - a), a + GOLDEN * (b - a))
        f_new = ref_signed_distance(zone, p0 + new_t[:, None] * axis)
        c, d = np.where(left, new_t, d), np.where(left, c, new_t)
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
    return np.minimum(fc, fd)


def ref_capsules(ko, qs, q_sub=None):
    robot, geo = ko.robot, ko.geometry
    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    pts = robot.link_plan.points(robot, qs)
    keep = geo.arm_checked
    p0, p1, radii = [pts[:, :-1][:, keep]], [pts[:, 1:][:, keep]], [geo.arm_radii[keep]]
    if q_sub is not None and robot.end_effector is not None:
        sub = robot.end_effector
        q_sub = np.broadcast_to(np.asarray(q_sub, dtype=float), (qs.shape[0], sub.n))
        sp = sub.link_plan.points(sub, q_sub, placement=sub.attachment_batch(robot, qs))
        p0.append(sp[:, :-1])
        p1.append(sp[:, 1:])
        radii.append(geo.sub_radii)
        hook = sp[:, -1] - robot.base[:3, 2] * geo.hook_radius
        p0.append(hook[:, None])
        p1.append(hook[:, None])
        radii.append(np.array([geo.hook_radius]))
    arm = np.arange(sum(len(r) for r in radii)) < int(np.count_nonzero(keep))
    return np.concatenate(p0, axis=1), np.concatenate(p1, axis=1), np.concatenate(radii), arm


def ref_distances(ko, p0, p1, radii, arm, cutoff=None):
    out = np.empty(p0.shape[:2] + (len(ko.zones),))
    axis = p1 - p0
    for k, zone in enumerate(ko.zones):
        skip = np.zeros_like(arm) if zone.applies == "all" else (~arm if zone.applies == "arm" else arm)
        if np.all(skip):
            out[..., k] = np.inf
            continue
        best = np.minimum(ref_signed_distance(zone, p0), ref_signed_distance(zone, p1))
        if zone.type != "halfspace":
            half = 0.5 * np.linalg.norm(axis, axis=-1)
            mid = ref_signed_distance(zone, p0 + 0.5 * axis)
            best = np.minimum(best, mid)
            todo = half > 1e-12
            if cutoff is not None:
                todo &= mid - half - radii[None] <= cutoff
            if np.any(todo):
                best[todo] = np.minimum(best[todo], ref_segment_min(zone, p0[todo], axis[todo]))
        out[..., k] = best - radii[None]
        out[:, skip, k] = np.inf
    return out


def ref_penetration(ko, qs, q_sub=None, margin=0.0):
    p0, p1, radii, arm = ref_capsules(ko, qs, q_sub)
    return np.sum(np.maximum(-ref_distances(ko, p0, p1, radii + margin, arm, cutoff=0.0), 0.0), axis=(1, 2))


def ref_clearances(ko, q, q_sub=None, cutoff=None):
    p0, p1, radii, arm = ref_capsules(ko, np.asarray(q, dtype=float)[None], q_sub)
    d = ref_distances(ko, p0, p1, radii, arm, cutoff=cutoff)[0].min(axis=0)
    return {z.name: float(v) for z, v in zip(ko.zones, d)}


def ref_hits(ko, q, q_sub=None, margin=0.0):
    p0, p1, radii, arm = ref_capsules(ko, np.asarray(q, dtype=float)[None], q_sub)
    d = ref_distances(ko, p0, p1, radii + margin, arm, cutoff=0.0)[0]
    return tuple(z.name for z, inside in zip(ko.zones, np.any(d < 0.0, axis=0)) if inside)


def ref_path(ko, q0, q1, q_sub0=None, q_sub1=None, margin=0.0):
    k = min(ko.samples_for(q0, q1, q_sub0, q_sub1), 200_000)
    s = np.linspace(0.0, 1.0, k + 1)
    qs = q0 + s[:, None] * (q1 - q0)
    qsub = None
    if q_sub0 is not None and q_sub1 is not None and ko.robot.end_effector is not None:
        qsub = q_sub0 + s[:, None] * (q_sub1 - q_sub0)
    p0, p1, radii, arm = ref_capsules(ko, qs, qsub)
    per_zone = np.sum(np.maximum(-ref_distances(ko, p0, p1, radii + margin, arm, cutoff=0.0), 0.0), axis=1)
    return s, per_zone.sum(axis=1), per_zone


def ref_segment_hit(ko, q0, q1, q_sub0=None, q_sub1=None, margin=0.0):
    s, _, per_zone = ref_path(ko, q0, q1, q_sub0, q_sub1, margin)
    hit = np.flatnonzero(per_zone.sum(axis=1) > 0.0)
    if hit.size == 0:
        return None
    k = int(hit[0])
    return float(s[k]), ko.zones[int(np.argmax(per_zone[k]))].name


# ---- the robots: every shipped one, with its zones and added ones of every kind ------------------------------


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def added_zones(robot, rng) -> tuple[Zone, ...]:
    """A turned box, a turned cylinder and a tilted half-space through tool points of random configurations
    (so that some configurations penetrate each), applying to all, the arm and the hook in turn."""
    reach = float(robot.workspace.reach)
    tips = robot.fk_batch(rng.uniform(robot.lower, robot.upper, size=(3, robot.n)))
    normal = _rotation(rng)[:, 2]
    return (
        Zone("box+", "box", "base", center=tips[0], axes=_rotation(rng), size=reach * rng.uniform(0.1, 0.5, 3),
             applies="all"),
        Zone("cyl+", "cylinder", "vessel", center=tips[1], axes=_rotation(rng), radius=0.15 * reach,
             length=0.6 * reach, applies="arm"),
        Zone("half+", "halfspace", "base", center=tips[2] - 0.3 * reach * normal, normal=normal,
             applies="hook" if robot.end_effector is not None else "all"),
    )


@pytest.fixture(scope="module", params=shipped_robots())
def case(request):
    """``(KeepOut with the robot's zones and added ones, rng)`` for one shipped robot."""
    robot = dhkit.load_robot(request.param)
    rng = np.random.default_rng(zlib.crc32(request.param.encode()))
    return KeepOut(robot, robot.keepout.zones + added_zones(robot, rng)), rng


def _q_subs(robot, rng, count):
    sub = robot.end_effector
    return None if sub is None else rng.uniform(sub.lower, sub.upper, size=(count, sub.n))


def test_signed_distances_equal_the_reference(case):
    ko, rng = case
    reach = float(ko.robot.workspace.reach)
    for zone in ko.zones:
        pts = zone.center + reach * rng.normal(size=(300, 3))
        np.testing.assert_allclose(zone.signed_distance(pts), ref_signed_distance(zone, pts), rtol=0, atol=TOL)
        grid = pts.reshape(10, 30, 3)  # any leading shape, and one point
        np.testing.assert_allclose(zone.signed_distance(grid), ref_signed_distance(zone, grid), rtol=0, atol=TOL)
        assert zone.signed_distance(pts[0]) == pytest.approx(float(ref_signed_distance(zone, pts[0])), abs=TOL)


def test_capsules_distances_and_penetrations_equal_the_reference(case):
    ko, rng = case
    robot = ko.robot
    qs = rng.uniform(robot.lower, robot.upper, size=(40, robot.n))
    q_subs = _q_subs(robot, rng, len(qs))
    margin = 0.02 * float(robot.workspace.reach)
    for sub in (None, q_subs):
        got, want = ko.capsules(qs, sub), ref_capsules(ko, qs, sub)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=0, atol=TOL)
        for cutoff in (None, 0.0, margin):
            np.testing.assert_allclose(ko._distances(*got, cutoff=cutoff), ref_distances(ko, *want, cutoff=cutoff),
                                       rtol=0, atol=TOL)
        for m in (0.0, margin):
            pen = ko.penetration_batch(qs, sub, margin=m)
            np.testing.assert_allclose(pen, ref_penetration(ko, qs, sub, margin=m), rtol=0, atol=TOL)
            assert np.array_equal(pen == 0.0, ref_penetration(ko, qs, sub, margin=m) == 0.0)
    assert np.any(ko.penetration_batch(qs, q_subs) > 0.0)  # the zones are in the way


def test_clearances_and_hits_equal_the_reference(case):
    ko, rng = case
    robot = ko.robot
    qs = rng.uniform(robot.lower, robot.upper, size=(12, robot.n))
    q_subs = _q_subs(robot, rng, len(qs))
    margin = 0.02 * float(robot.workspace.reach)
    for i, q in enumerate(qs):
        for sub in (None,) if q_subs is None else (None, q_subs[i]):
            for cutoff in (None, 0.0, 5 * margin):
                got, want = ko.clearances(q, sub, cutoff=cutoff), ref_clearances(ko, q, sub, cutoff=cutoff)
                assert got.keys() == want.keys()
                for name in got:
                    assert got[name] == pytest.approx(want[name], abs=TOL)
            assert ko.clearance(q, sub) == pytest.approx(min(ref_clearances(ko, q, sub).values()), abs=TOL)
            for m in (0.0, margin):
                assert ko.hits(q, sub, margin=m) == ref_hits(ko, q, sub, margin=m)


def test_path_penetration_and_segment_hit_equal_the_reference(case):
    ko, rng = case
    robot = ko.robot
    sub = robot.end_effector
    margin = 0.01 * float(robot.workspace.reach)
    hits = 0
    for _ in range(6):
        q0 = rng.uniform(robot.lower, robot.upper)
        q1 = np.clip(q0 + 0.2 * (robot.upper - robot.lower) * rng.uniform(-1, 1, robot.n), robot.lower, robot.upper)
        subs = (None, None) if sub is None else tuple(rng.uniform(sub.lower, sub.upper, size=(2, sub.n)))
        s, pen, per_zone = ko.path_penetration(q0, q1, *subs, margin=margin)
        s_ref, pen_ref, per_zone_ref = ref_path(ko, q0, q1, *subs, margin=margin)
        np.testing.assert_array_equal(s, s_ref)
        np.testing.assert_allclose(pen, pen_ref, rtol=0, atol=TOL)
        np.testing.assert_allclose(per_zone, per_zone_ref, rtol=0, atol=TOL)
        got, want = ko.segment_hit(q0, q1, *subs, margin=margin), ref_segment_hit(ko, q0, q1, *subs, margin=margin)
        assert got == want
        hits += got is not None
    assert hits > 0


def ref_braking_distance(guard, q, qdot, q_sub=None, qdot_sub=None):
    """KeepOutGuard.braking_distance as it was: levers from the numpy frames and SubChain.pose."""
    from dhkit.control.keepout import braking_travel as travel  # the joints' travel; the levers are the reference

    robot = guard.robot
    d = travel(robot, np.asarray(qdot, dtype=float))
    total = 0.0
    if np.any(d > 0):
        frames, tool = robot.joint_frames_batch(np.asarray(q, dtype=float)[None])
        points = [frames[0, :, :3, 3], tool[0, None, :3, 3]]
        sub = robot.end_effector
        if sub is not None and q_sub is not None:
            points.append(sub.pose(robot, q, q_sub).frames[:, :3, 3])
        pts = np.concatenate(points)
        pad = 2.0 * max(guard.keepout.geometry.arm_radii.max(initial=0.0), guard.keepout.geometry.hook_radius)
        for i in np.flatnonzero(d > 0):
            if robot.revolute[i]:
                o, z = frames[0, i, :3, 3], frames[0, i, :3, 2]
                rel = pts - o
                total += float(d[i]) * (float(np.linalg.norm(rel - np.outer(rel @ z, z), axis=1).max()) + pad)
            else:
                total += float(d[i])
    if q_sub is not None and qdot_sub is not None and robot.end_effector is not None:
        total += float(np.sum(travel(robot.end_effector, np.asarray(qdot_sub, dtype=float))))
    return total


def test_the_braking_distance_equals_the_reference(case):
    from dhkit.control.keepout import KeepOutGuard

    ko, rng = case
    robot = ko.robot
    guard = KeepOutGuard(robot)
    guard.keepout = ko
    sub = robot.end_effector
    for _ in range(10):
        q = rng.uniform(robot.lower, robot.upper)
        qdot = robot.velocity_limit * rng.uniform(-1, 1, robot.n)
        subs = (None, None)
        if sub is not None:
            subs = (rng.uniform(sub.lower, sub.upper), sub.velocity_limit * rng.uniform(-1, 1, sub.n))
        for args in ((q, qdot), (q, qdot) + subs):
            assert guard.braking_distance(*args) == pytest.approx(ref_braking_distance(guard, *args), rel=1e-12,
                                                                  abs=TOL)


@pytest.mark.parametrize("kind", ["box", "cylinder", "halfspace"])
def test_the_golden_section_minimum_is_within_its_tolerance_of_dense_sampling(kind):
    rng = np.random.default_rng(11)
    zone = Zone("z", kind, "base", center=rng.normal(size=3), axes=_rotation(rng), size=[1.0, 0.4, 2.0],
                radius=0.5, length=1.5, normal=_rotation(rng)[:, 2])
    packed = keepout_arrays.PackedZones.of([zone])
    p0 = rng.normal(scale=2.0, size=(200, 3))
    axis = rng.normal(scale=2.0, size=(200, 3))
    got = np.empty(200)
    keepout_core.segment_minima(*packed.args[:5], 0, p0, axis, got)
    t = np.linspace(0.0, 1.0, 20001)
    dense = ref_signed_distance(zone, p0[None] + t[:, None, None] * axis[None]).min(axis=0)
    length = np.linalg.norm(axis, axis=1)
    # the search's answer is the distance at a point of the segment (never below the true minimum), within
    # SEGMENT_TOL segment lengths of the minimiser; dense sampling is within half its spacing above the minimum
    assert np.all(got >= dense - length * 0.5 / 20000 - 1e-12)
    assert np.all(got <= dense + length * keepout_core.SEGMENT_TOL + 1e-12)
    np.testing.assert_allclose(got, ref_segment_min(zone, p0, axis), rtol=0, atol=TOL)


def test_warmed_kernels_take_every_callers_arrays_without_compiling_again():
    """After the warm-up (the controller's, before its first tick) no input form makes numba compile a second
    version: read-only, strided, integer and list inputs are converted to the one compiled type."""
    robot = dhkit.load_robot("knuckle")
    ko = robot.keepout
    ko.warm_up()
    kernels = (keepout_core.capsules, keepout_core.distances, keepout_core.zone_checks,
               keepout_core.signed_distances, keepout_core.joint_levers)
    before = [len(k.signatures) for k in kernels]
    assert before == [1] * len(kernels)
    home = robot.home.copy()
    home.setflags(write=False)
    wide = np.repeat(robot.home[None], 3, axis=0)[:, ::1][::2]  # a strided view
    for q in (home, list(robot.home), wide, np.zeros(robot.n, dtype=np.int32)):
        ko.penetration_batch(q)
        ko.penetration_batch(q, q_sub=[5])
        ko.hits(np.atleast_2d(q)[0], q_sub=np.array([5.0])[::1])
        ko.clearances(np.atleast_2d(q)[0], [5.0], cutoff=1.0)
        ko.joint_levers(np.atleast_2d(q)[0], [5.0])
    ko.path_penetration(home, robot.home + 0.01, [5.0], [6.0])
    ko.zones[0].signed_distance(robot.fk_batch(wide))
    assert [len(k.signatures) for k in kernels] == before


def test_an_unusable_numba_cache_costs_a_compile_not_an_error(tmp_path):
    """A cache whose files cannot be read (a corrupt index) is flushed and left out: the checks still answer,
    the same answers (compiled in memory for that process)."""
    robot = dhkit.load_robot("ur5e")
    qs = np.random.default_rng(3).uniform(robot.lower, robot.upper, size=(20, robot.n))
    code = (
        "import logging, sys, numpy as np, dhkit\n"
        "from dhkit.model import keepout_core as k\n"
        "logging.basicConfig(level=logging.WARNING)\n"
        "def broken(*a, **kw):\n"
        "    raise EOFError('truncated index')\n"
        "for d in k.dispatchers():\n"
        "    d._cache._cache_file.load = broken\n"
        "qs = np.array(eval(sys.stdin.read()))\n"
        "print(repr(dhkit.load_robot('ur5e').keepout.penetration_batch(qs).tolist()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], input=repr(qs.tolist()), capture_output=True, text=True,
                         timeout=900, env={"NUMBA_CACHE_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert "unusable" in out.stderr and "truncated index" in out.stderr
    got = np.array(eval(out.stdout.strip().splitlines()[-1]))
    np.testing.assert_array_equal(got, robot.keepout.penetration_batch(qs))
    assert np.any(got > 0) and np.any(got == 0)
