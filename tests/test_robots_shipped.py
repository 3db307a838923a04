"""The shipped robots: golden FK values (by hand and from independent models), and every robot through
fk, ik, grid-report and a served session with no per-robot code.

Independent sources: roboticstoolbox-python's own D-H models (Panda, PUMA 560, UR5; the ``peers``
extra: skipped with a reason when missing), KUKA's URDF of the iiwa 14 and ABB's of the IRB 120
(ROS-Industrial) and Kinova's URDF of the Gen3 (ros_kortex), vendored in tests/data with their licences.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit_cli.main import app

DATA = Path(__file__).parent / "data"
NEW = ["ur5e", "panda", "iiwa14", "irb120", "puma560", "gen3", "stiffboom", "sts"]
deg = np.radians
runner = CliRunner()


def close(a, b, tol=1e-9):
    return np.allclose(np.asarray(a), np.asarray(b), atol=tol, rtol=0)


def rtb_models():
    try:
        import roboticstoolbox as rtb
    except ImportError as exc:  # the peers extra is optional
        pytest.skip(f"roboticstoolbox-python not installed ({exc}); pip install -e '.[peers]'")
    return rtb.models.DH


def samples(robot, n=20, seed=3):
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, size=(n, robot.n))


def test_all_eight_ship_with_a_source_and_si_limits():
    assert set(NEW) <= set(dhkit.shipped_robots())
    for name in NEW:
        r = dhkit.load_robot(name)
        assert len(r.source) > 200, name  # where every number comes from
        assert np.all(r.velocity_limit > 0) and np.all(r.lower < r.upper)


# ---- golden values, by hand from each maker's table --------------------------------------------------
def test_ur5e_zero_pose_is_the_makers():
    r = dhkit.load_robot("ur5e")
    # q = 0: arm stretched along -x: x = a2 + a3, y = -(d4 + d6), z = d1 - d5; the flange faces -y.
    t = r.fk(np.zeros(6))
    assert close(t[:3, 3], [-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997])
    assert close(t[:3, 2], [0, -1, 0])
    assert np.degrees(r.upper).tolist() == [360] * 6 and close(np.degrees(r.velocity_limit), [180] * 6)


def test_ur5e_structure_matches_rtb_ur5():
    # UR5 and UR5e share the maker's D-H layout with other numbers: put the UR5 numbers (rtb's own)
    # into our ur5e file, and the FK must equal rtb's UR5 model exactly.
    models = rtb_models()
    ur5 = models.UR5()
    from importlib import resources

    text = (resources.files("dhkit.robots") / "ur5e.xml").read_text()
    for ours, theirs in (('d="0.1625"', f'd="{ur5.links[0].d!r}"'), ('a="-0.425"', f'a="{ur5.links[1].a!r}"'),
                         ('a="-0.3922"', f'a="{ur5.links[2].a!r}"'), ('d="0.1333"', f'd="{ur5.links[3].d!r}"'),
                         ('d="0.0997"', f'd="{ur5.links[4].d!r}"'), ('d="0.0996"', f'd="{ur5.links[5].d!r}"')):
        assert ours in text
        text = text.replace(ours, theirs)
    r = dhkit.robot_from_string(text)
    for q in samples(r):
        assert close(r.fk(q), ur5.fkine(q).A)


def test_panda_matches_rtb_and_the_makers_zero_pose():
    r = dhkit.load_robot("panda")
    # q = 0: x = a4 + a5 + a7 = 0.0825 - 0.0825 + 0.088; z = d1 + d3 + d5 - flange = 0.333 + 0.316 + 0.384 - 0.107.
    t = r.fk(np.zeros(7))
    assert close(t[:3, 3], [0.088, 0, 0.926]) and close(t[:3, 2], [0, 0, -1])
    panda = rtb_models().Panda()
    assert close(panda.qlim.T, np.column_stack([r.lower, r.upper]))
    for q in samples(r):  # rtb's model ends at the hand: its tool is flange -> hand
        assert close(r.fk(q) @ panda.tool.A, panda.fkine(q).A)


def test_puma560_matches_rtb():
    r = dhkit.load_robot("puma560")
    puma = rtb_models().Puma560()
    assert close(puma.qlim.T, np.column_stack([r.lower, r.upper]), 1e-4)
    for q in samples(r):
        assert close(r.fk(q), puma.fkine(q).A)


def test_iiwa14_matches_kukas_urdf():
    # KUKA's URDF (ROS-Industrial) has the same joint senses; its CAD offsets of 0.436 mm at A2 and A4
    # are not in the datasheet's D-H, hence the 1 mm tolerance on position (and none on the axes' sense).
    import pinocchio as pin

    r = dhkit.load_robot("iiwa14")
    model = pin.buildModelFromXML((DATA / "lbr_iiwa_14_r820.urdf").read_text())
    data = model.createData()
    tool = model.getFrameId("tool0")
    urdf_limits = np.array([[model.lowerPositionLimit[i], model.upperPositionLimit[i]] for i in range(7)])
    assert close(urdf_limits, np.column_stack([r.lower, r.upper]), 1e-3)
    assert close(model.velocityLimit, r.velocity_limit, 1e-3)
    for q in samples(r):
        pin.framesForwardKinematics(model, data, q)
        ref = data.oMf[tool].homogeneous
        t = r.fk(q)
        assert close(t[:3, 3], ref[:3, 3], 1e-3)
        assert close(t[:3, 2], ref[:3, 2], 2e-3)  # the flange normal
    assert close(r.position(np.zeros(7)), [0, 0, 0.36 + 0.42 + 0.4 + 0.126])


def test_irb120_matches_abbs_urdf():
    # ABB's ROS-Industrial description (abb_experimental, Apache-2.0, xacro expanded by substitution):
    # same lengths, joint senses, limits, speeds and tool0 frame as the product specification's numbers.
    import pinocchio as pin

    r = dhkit.load_robot("irb120")
    model = pin.buildModelFromXML((DATA / "irb120_3_58.urdf").read_text())
    data = model.createData()
    tool = model.getFrameId("tool0")
    assert close(model.lowerPositionLimit, r.lower, 1e-5) and close(model.upperPositionLimit, r.upper, 1e-5)
    assert close(model.velocityLimit, r.velocity_limit, 1e-4)
    for q in samples(r):
        pin.framesForwardKinematics(model, data, q)
        assert close(r.fk(q), data.oMf[tool].homogeneous)


def test_irb120_calibration_pose_and_shoulder_forward():
    r = dhkit.load_robot("irb120")
    # calibration pose: wrist centre 302 mm ahead of axis 3 and 70 mm above it; flange 72 mm further on.
    t = r.fk(np.zeros(6))
    assert close(t[:3, 3], [0.302 + 0.072, 0, 0.29 + 0.27 + 0.07]) and close(t[:3, 2], [1, 0, 0])
    # axis 2 at +90 (forward): the upper arm lies along +x, the forearm offset points forward, the forearm down.
    assert close(r.position(deg([0, 90, 0, 0, 0, 0])), [0.27 + 0.07, 0, 0.29 - 0.302 - 0.072])
    # axis 3 positive is down: +70 dips the forearm below horizontal.
    assert r.position(deg([0, 0, 70, 0, 0, 0]))[2] < 0.29 + 0.27


def test_gen3_zero_pose_is_straight_up():
    r = dhkit.load_robot("gen3")
    # every link in line: height = 0.2848 + 0.4208 + 0.3143 + 0.1674; side offsets 0.0118 + 0.0128 (-y).
    t = r.fk(np.zeros(7))
    assert close(t[:3, 3], [0, -(0.0118 + 0.0128), 0.2848 + 0.4208 + 0.3143 + 0.1674])
    assert close(t[:3, 2], [0, 0, 1])


def test_gen3_matches_kinovas_urdf():
    # Kinova's own URDF (ros_kortex, BSD-3-Clause, vendored): the user guide's D-H has the same joint
    # senses and tool frame; the URDF rounds pi/2 to 1.5708 and its offsets to 0.01 mm, hence 1 mm.
    import pinocchio as pin

    r = dhkit.load_robot("gen3")
    model = pin.buildModelFromXML((DATA / "GEN3-7DOF-NOVISION_FOR_URDF_ARM_V12.urdf").read_text())
    data = model.createData()
    tool = model.getFrameId("end_effector_link")
    assert close(model.velocityLimit, r.velocity_limit, 1e-3)
    for q in samples(r):
        qp = pin.neutral(model)
        for i, v in enumerate(q):
            j = model.joints[i + 1]
            qp[j.idx_q:j.idx_q + j.nq] = (np.cos(v), np.sin(v)) if j.nq == 2 else v
        pin.framesForwardKinematics(model, data, qp)
        ref, t = data.oMf[tool].homogeneous, r.fk(q)
        assert close(t[:3, 3], ref[:3, 3], 1e-3) and close(t[:3, :3], ref[:3, :3], 1e-4)


def test_stiffboom_luffs_telescopes_and_the_hook_hangs():
    r = dhkit.load_robot("stiffboom")
    # slew 90: radial is +y; luff 30: boom (14 + 4 m) from the foot at 1 m out and 6 m up.
    q = [deg(90), deg(30), 4.0]
    tip = [0, 1 + 18 * np.cos(deg(30)), 6 + 18 * np.sin(deg(30))]
    assert close(r.position(q), tip)
    hook = r.end_effector.pose(r, q, [10.0]).tool_position
    assert close(hook, np.array(tip) - [0, 0, 10])


def test_sts_gantry_trolley_and_hoist_are_cartesian():
    r = dhkit.load_robot("sts")
    assert [j.type for j in r.joints] == ["prismatic", "prismatic"]
    # gantry along the quay (y), trolley out to sea (x), at the trolley rail height 48 m.
    assert close(r.position([7.0, 30.0]), [30, 7, 48])
    assert close(r.end_effector.pose(r, [7.0, 30.0], [40.0]).tool_position, [30, 7, 8])


# ---- every robot through the commands, with no per-robot code ------------------------------------------
def cli(*args):
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("name", dhkit.shipped_robots())
def test_every_robot_fk_and_ik_from_the_cli(name):
    r = dhkit.load_robot(name)
    q = r.clamp(r.home + 0.2 * (r.upper - r.lower))
    target = r.position(q)
    data = json.loads(cli("fk", name, *map(str, r.to_file_units(q)), "--json"))
    assert close(data["position"], target)
    res = json.loads(cli("ik", name, *map(str, target), "--solver", "dls", "--json"))
    assert res["error"] < 1e-3 and res["success"], res


@pytest.mark.slow
def test_every_new_robot_in_a_grid_report(tmp_path):
    out = tmp_path / "grid"
    cli("grid-report", *sum((["--robot", n] for n in NEW), []), "--solver", "dls", "--n", "2", "--out", str(out),
        "--json")
    for name in NEW:
        assert any(p.name.startswith(name) for p in out.iterdir()), name


@pytest.mark.slow
@pytest.mark.parametrize("name", NEW)
def test_every_new_robot_is_served_and_viewed(name):
    from dhkit.devices.script import make_path
    from dhkit.live.session import run_local

    r = dhkit.load_robot(name)
    res = run_local(r, make_path("circle", radius=0.05, period=2.0), duration=1.0, rate=50.0)
    assert len(res.commands) > 10 and len(res.theta) > 10, name
    assert np.all(res.theta >= r.lower - 1e-9) and np.all(res.theta <= r.upper + 1e-9)
    assert np.ptp(res.tool, axis=0).max() > 0, "the tool did not move"
