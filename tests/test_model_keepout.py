"""Keep-out zones: parsing (and refusing) <keepout>, the capsule geometry, and the KeepOut checks."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import RobotFileError
from dhkit.model.fingerprint import fingerprint
from dhkit.model.geometry import default_link_radius
from dhkit.model.robot import robot_from_string
from dhkit.model.robotfile import parse_robot
from dhkit.model.zones import Zone

ARM = """<?xml version="1.0"?>
<robot name="arm2">
  <kinematics convention="standard" angle="deg" length="{unit}">
    <joint name="j1" type="revolute" theta="0" d="{d}" a="0" alpha="90" min="-180" max="180" velocity="90"{radius}/>
    <joint name="j2" type="revolute" theta="0" d="0" a="{a}" alpha="0" min="-180" max="180" velocity="90"/>
    <joint name="j3" type="revolute" theta="0" d="0" a="{a}" alpha="0" min="-180" max="180" velocity="90"/>
  </kinematics>
{zones}
</robot>
"""


def arm(zones: str = "", unit: str = "m", radius: str = "", path: str = "arm.xml"):
    scale = 1000.0 if unit == "mm" else 1.0
    xml = ARM.format(unit=unit, d=0.4 * scale, a=0.5 * scale, zones=zones, radius=radius)
    return robot_from_string(xml, path)


WALL = '<keepout name="wall" type="box" xyz="0.8 0 0.4" size="0.1 2 2"/>'


# ---- parsing -------------------------------------------------------------------------------------------


def test_zones_are_parsed_in_the_files_unit_and_the_base_frame():
    r = arm('<keepout name="wall" type="box" xyz="800 0 400" size="100 2000 2000"/>\n'
            '<keepout name="post" type="cylinder" xyz="0 -600 0" radius="50" length="2000"/>\n'
            '<keepout name="floor" type="halfspace" xyz="0 0 -10" normal="0 0 5"/>', unit="mm")
    ko = r.keepout
    assert bool(ko) and ko.names == ("wall", "post", "floor")
    wall, post, floor = ko.zones
    assert wall.type == "box" and wall.frame == "base" and wall.applies == "all"
    np.testing.assert_allclose(wall.center, [0.8, 0, 0.4])
    np.testing.assert_allclose(wall.size, [0.1, 2, 2])
    assert post.radius == pytest.approx(0.05) and post.length == pytest.approx(2.0)
    np.testing.assert_allclose(floor.normal, [0, 0, 1])  # normalised
    np.testing.assert_allclose(floor.center, [0, 0, -0.01])
    assert wall.line == 8 and post.line == 9


def test_no_zones_is_an_empty_falsy_keepout():
    r = arm()
    assert not r.keepout and r.keepout.zones == ()
    assert r.keepout.penetration_batch(np.zeros((4, 3))).tolist() == [0.0] * 4
    assert r.keepout.clearance(np.zeros(3)) == np.inf
    assert r.keepout.hits(np.zeros(3)) == () and r.keepout.segment_hit(np.zeros(3), np.ones(3)) is None


def test_vessel_zones_go_through_the_mount():
    knuckle = dhkit.load_robot("knuckle")
    mount = knuckle.mount.placement  # the base in the vessel frame
    deck = knuckle.keepout.zones[0]
    assert deck.frame == "vessel"
    # the deck's centre (vessel origin) in the base frame is the inverse placement of the vessel's origin
    np.testing.assert_allclose(deck.center, np.linalg.inv(mount)[:3, 3])
    # the deck's top face is the base's plane z = 0 (the mount is 4 m above the centre of motion)
    assert deck.signed_distance(np.array([[0.0, 0.0, 0.0]]))[0] == pytest.approx(0.0, abs=1e-9)
    assert deck.signed_distance(np.array([[0.0, 0.0, -1.0]]))[0] < 0


BAD = [
    ('<keepout name="z" type="sphere" xyz="0 0 0"/>', "keepout.type", "'sphere' is not valid"),
    ('<keepout name="z" type="box" xyz="1 1 1"/>', "keepout.size", "missing required attribute 'size'"),
    ('<keepout name="z" type="box" xyz="1 1 1" size="1 0 1"/>', "keepout.size", "must be positive"),
    ('<keepout name="z" type="box" xyz="1 1" size="1 1 1"/>', "keepout.xyz", "expected 3"),
    ('<keepout name="z" type="box" size="1 1 1"/>', "keepout.xyz", "missing required attribute 'xyz'"),
    ('<keepout name="z" type="box" xyz="1 1 1" size="1 1 1" radius="2"/>', "keepout.radius",
     "does not apply to a box zone"),
    ('<keepout name="z" type="cylinder" xyz="1 1 1" radius="-1" length="1"/>', "keepout.radius", "positive"),
    ('<keepout name="z" type="cylinder" xyz="1 1 1" radius="1"/>', "keepout.length", "missing required"),
    ('<keepout name="z" type="halfspace" xyz="0 0 -1" normal="0 0 0"/>', "keepout.normal", "zero length"),
    ('<keepout name="z" type="halfspace" xyz="0 0 -1" normal="0 0 nan"/>', "keepout.normal", "non-finite"),
    ('<keepout name="z" type="box" xyz="5 5 5" size="1 1 1" frame="ship"/>', "keepout.frame", "'ship' is not valid"),
    ('<keepout name="z" type="box" xyz="5 5 5" size="1 1 1" frame="vessel"/>', "keepout.frame", "needs a <mount>"),
    ('<keepout name="z" type="box" xyz="5 5 5" size="1 1 1" applies="boom"/>', "keepout.applies", "not valid"),
    ('<keepout name=" " type="box" xyz="5 5 5" size="1 1 1"/>', "keepout.name", "empty"),
    ('<keepout name="z" type="box" xyz="0 0 0" size="1 1 1"/>', "keepout", "contains the robot's base"),
    ('<keepout name="z" type="box" xyz="5 5 5" size="1 1 1e9"/>', "keepout.size", "limited to"),
    ('<keepout name="z" type="box" xyz="5 5 5" size="1 1 1"><joint/></keepout>', "joint", "misplaced"),
    ('<keepout name="z" type="box" xyz="5 5 5" size="1 1 1"/>\n<keepout name="z" type="box" xyz="9 5 5" '
     'size="1 1 1"/>', "keepout.name", "duplicate zone name 'z' (first on line 8)"),
]


@pytest.mark.parametrize(("zones", "fld", "message"), BAD)
def test_malformed_zones_are_refused_with_file_line_and_field(zones, fld, message):
    with pytest.raises(RobotFileError) as err:
        arm(zones, path="robots/mine.xml")
    text = str(err.value)
    assert text.startswith("robots/mine.xml:") and f": {fld}: " in text and message in text, text
    assert "\n" not in text
    line = int(text.split(":")[1])
    assert line >= 8  # the zone's own line (or the misplaced child's), not the file's start


def test_keepout_before_kinematics_is_refused():
    xml = ARM.format(unit="m", d=0.4, a=0.5, zones="", radius="").replace(
        "<kinematics", WALL + "\n  <kinematics")
    with pytest.raises(RobotFileError, match=r"mine.xml:3: keepout: <keepout> must come after <kinematics>"):
        parse_robot(xml, "mine.xml")


def test_link_radius_override_and_the_default_rule():
    plain = arm()
    geo = plain.link_geometry
    assert geo.default_radius == pytest.approx(default_link_radius(plain.workspace.reach))
    assert np.allclose(geo.arm_radii, geo.default_radius)
    thick = arm(radius=' radius="0.08"')
    owners = thick.link_geometry.arm_owner
    radii = dict(zip(owners, thick.link_geometry.arm_radii))
    assert radii["j1"] == pytest.approx(0.08) and radii["j2"] == pytest.approx(geo.default_radius)
    with pytest.raises(RobotFileError, match=r"joint.radius: link radius must be positive"):
        arm(radius=' radius="0"')


def test_the_fingerprint_covers_acceleration_mount_keepout_and_radii():
    base = arm()
    fp = fingerprint(base.spec)
    assert fingerprint(arm(WALL).spec) != fp
    assert fingerprint(arm(WALL.replace("0.8 0 0.4", "0.9 0 0.4")).spec) != fingerprint(arm(WALL).spec)
    assert fingerprint(arm(WALL.replace('"/>', '" applies="arm"/>')).spec) != fingerprint(arm(WALL).spec)
    assert fingerprint(arm(radius=' radius="0.08"').spec) != fp
    accel = ARM.format(unit="m", d=0.4, a=0.5, zones="", radius=' acceleration="100"')
    assert fingerprint(parse_robot(accel)) != fp
    mounted = ARM.format(unit="m", d=0.4, a=0.5, zones='<mount xyz="1 0 2"/>', radius="")
    moved = ARM.format(unit="m", d=0.4, a=0.5, zones='<mount xyz="1 0 3"/>', radius="")
    assert len({fp, fingerprint(parse_robot(mounted)), fingerprint(parse_robot(moved))}) == 3
    # the name, description and units do not count
    assert fingerprint(arm(unit="mm").spec) == fp


# ---- geometry ------------------------------------------------------------------------------------------


def test_signed_distances_of_the_three_shapes():
    box = Zone("b", "box", "base", center=[1, 0, 0], size=[2, 2, 2])
    cyl = Zone("c", "cylinder", "base", center=[0, 0, 0], radius=1.0, length=4.0)
    half = Zone("h", "halfspace", "base", center=[0, 0, 1], normal=[0, 0, 1])
    pts = np.array([[1, 0, 0], [3, 0, 0], [3, 2, 0], [1, 0, 0.5]], dtype=float)
    np.testing.assert_allclose(box.signed_distance(pts), [-1, 1, np.sqrt(2), -0.5])
    np.testing.assert_allclose(cyl.signed_distance(pts), [0, 2, np.hypot(3, 2) - 1, 0])
    np.testing.assert_allclose(half.signed_distance(pts), [-1, -1, -1, -0.5])
    assert box.thickness == 2 and cyl.thickness == 2 and half.thickness == np.inf


def _brute_penetration(ko, q, q_sub=None):
    """The same sum by dense sampling of every capsule's axis: a check of the golden-section search."""
    p0, p1, radii, arm_mask = ko.capsules(np.asarray(q, dtype=float)[None], q_sub)
    t = np.linspace(0, 1, 4001)[:, None, None]
    pts = p0[0][None] + t * (p1[0] - p0[0])[None]
    total = 0.0
    for zone in ko.zones:
        mask = arm_mask if zone.applies == "arm" else (~arm_mask if zone.applies == "hook" else np.ones_like(arm_mask))
        d = zone.signed_distance(pts).min(axis=0) - radii
        total += float(np.sum(np.maximum(-d, 0.0)[mask]))
    return total


def test_penetration_matches_dense_sampling_on_the_crane_and_an_arm():
    rng = np.random.default_rng(7)
    for robot, q_sub in ((dhkit.load_robot("knuckle"), np.array([12.0])), (arm(
            WALL + '\n<keepout name="post" type="cylinder" xyz="0 -0.6 0" radius="0.1" length="2"/>'), None)):
        qs = robot.lower + (robot.upper - robot.lower) * rng.random((60, robot.n))
        pen = robot.keepout.penetration_batch(qs, q_sub=q_sub)
        assert np.any(pen > 0) and np.any(pen == 0)
        # sampling every 1/4000 of a segment finds a minimum at most half a sample above the true one
        # (a box's edge is a kink): the search may only be deeper, and by no more than that
        slack = 0.5 / 4000 * robot.workspace.reach * 4
        for q, p in zip(qs, pen):
            brute = _brute_penetration(robot.keepout, q, q_sub)
            assert brute - 1e-9 <= p <= brute + slack


def test_hits_clearance_and_the_batch_agree():
    robot = arm(WALL)
    ko = robot.keepout
    straight = np.zeros(3)  # the arm along x: 1 m out at 0.4 m high, through the wall at x = 0.75..0.85
    folded = np.radians([0.0, 90.0, 0.0])  # straight up: clear
    assert ko.hits(straight) == ("wall",) and ko.clearance(straight) < 0
    assert ko.hits(folded) == () and ko.clearance(folded) > 0
    r = robot.link_geometry.default_radius
    # folded: the nearest capsule point is the upright arm's axis at x = 0, the wall's face at 0.75
    assert ko.clearance(folded) == pytest.approx(0.75 - r, abs=1e-6)
    pen = ko.penetration_batch(np.stack([straight, folded]))
    assert pen[0] > 0 and pen[1] == 0
    assert ko.penetration_batch(folded, margin=0.8)[0] > 0  # a margin inflates the capsules


def test_applies_arm_lets_the_hook_in_and_applies_hook_keeps_only_it_out():
    knuckle = dhkit.load_robot("knuckle")
    ko = knuckle.keepout
    home = knuckle.home  # the jib forward over the deck, 8 m up
    assert ko.hits(home) == ()
    # a 20 m rope puts the hook 12 m below the deck's top, inside the hull: the deck is for the arm only
    assert ko.hits(home, q_sub=[20.0]) == ()
    hook_only = robot_from_string(open(knuckle_file()).read().replace('applies="arm"', 'applies="hook"'))
    assert hook_only.keepout.hits(home, q_sub=[20.0]) == ("deck",)
    assert hook_only.keepout.hits(home) == ()  # no q_sub: the arm only
    down = home.copy()
    down[1] = np.radians(-20.0)  # luffed down 20 degrees: the jib tip at 8 - 33.5 sin 20 < 0
    assert ko.hits(down) == ("deck",)


def knuckle_file():
    from importlib import resources

    return str(resources.files("dhkit.robots") / "knuckle.xml")


# ---- motion ---------------------------------------------------------------------------------------------


def test_segment_hit_finds_the_first_contact_and_the_bound_holds():
    robot = arm(WALL)
    ko = robot.keepout
    up, down = np.radians([0.0, 90.0, 0.0]), np.radians([0.0, -90.0, 0.0])
    hit = ko.segment_hit(up, down)
    assert hit is not None and hit[1] == "wall" and 0.0 < hit[0] < 1.0
    # just before s the arm is clear, at s it touches
    s = hit[0]
    n = ko.samples_for(up, down)
    assert ko.hits(up + (s - 1.0 / n) * (down - up)) == () and ko.hits(up + s * (down - up)) == ("wall",)
    # the sampling bound: no point moves more than max_step between samples (checked on the capsule ends)
    qs = up + np.linspace(0, 1, n + 1)[:, None] * (down - up)
    p0, p1, _, _ = ko.capsules(qs)
    moved = np.linalg.norm(np.diff(np.concatenate([p0, p1], axis=1), axis=0), axis=-1).max()
    assert moved <= ko.max_step * (1 + 1e-9)
    # a motion away from the wall is clear; a start inside is contact at s = 0
    assert ko.segment_hit(up, np.radians([0.0, 120.0, 0.0])) is None
    assert ko.segment_hit(np.zeros(3), up) == (0.0, "wall")


def test_a_thin_wall_is_not_jumped_over():
    # 1 cm thick, with a big joint step: the arm's tip sweeps 2 m through it in one call
    thin = arm('<keepout name="sheet" type="box" xyz="0.6 0 0.4" size="0.01 2 2"/>')
    ko = thin.keepout
    assert ko.max_step <= 0.25 * 0.01
    a, b = np.radians([60.0, 0.0, 0.0]), np.radians([-60.0, 0.0, 0.0])
    assert ko.hits(a) == () and ko.hits(b) == ()
    assert ko.segment_hit(a, b) is not None and ko.segment_hit(a, b)[1] == "sheet"


def test_the_rope_and_hook_count_with_q_sub():
    knuckle = dhkit.load_robot("knuckle")
    ko = knuckle.keepout
    xml = open(knuckle_file()).read().replace(
        "</robot>", '<keepout name="sea" type="halfspace" xyz="0 0 -10" normal="0 0 1" applies="hook"/></robot>')
    sea = robot_from_string(xml).keepout
    home = np.zeros(knuckle.n)  # boom and jib level: the tip 8 m above the deck
    assert sea.hits(home, q_sub=[5.0]) == () and sea.hits(home, q_sub=[30.0]) == ("sea",)
    hit = sea.segment_hit(home, home, [5.0], [30.0])
    # the hook sphere's bottom (2 hook radii below the rope's end) reaches z = -10 at rope 18 - 2 r_hook
    r_hook = ko.geometry.hook_radius
    rope_at = 5.0 + hit[0] * 25.0
    assert hit[1] == "sea" and rope_at == pytest.approx(18.0 - 2 * r_hook, abs=0.05)
