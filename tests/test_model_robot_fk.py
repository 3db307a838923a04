"""FK agreement: Pinocchio == numpy batch == URDF (Pinocchio, Placo), for both conventions and joint types."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import dhkit
from dhkit.model.dh import DHJoint, pose, rot_x, rot_z, trans
from dhkit.model.robot import robot_from_string

TOL = 1e-12


def random_robot_xml(seed: int, convention: str) -> str:
    """A random D-H robot with mixed joint types, base and tool, in degrees and millimetres."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 7))
    rows = []
    for i in range(n):
        prismatic = rng.random() < 0.35
        lo, hi = (sorted(rng.uniform(-300, 300, 2)) if prismatic else sorted(rng.uniform(-170, 170, 2)))
        rows.append(
            f'<joint name="j{i}" type="{"prismatic" if prismatic else "revolute"}" '
            f'theta="{rng.uniform(-180, 180):.6f}" d="{rng.uniform(-400, 400):.6f}" '
            f'a="{rng.uniform(0, 500):.6f}" alpha="{rng.choice([-90, 0, 90, rng.uniform(-180, 180)]):.6f}" '
            f'min="{lo:.6f}" max="{hi:.6f}" velocity="50"/>')
    b = " ".join(f"{v:.4f}" for v in rng.uniform(-100, 100, 3))
    br = " ".join(f"{v:.4f}" for v in rng.uniform(-30, 30, 3))
    t = " ".join(f"{v:.4f}" for v in rng.uniform(-50, 50, 3))
    tr = " ".join(f"{v:.4f}" for v in rng.uniform(-90, 90, 3))
    return (f'<robot name="rand{seed}"><kinematics convention="{convention}" angle="deg" length="mm">'
            f'<base xyz="{b}" rpy="{br}"/>{"".join(rows)}<tool xyz="{t}" rpy="{tr}"/></kinematics></robot>')


def reference_fk(robot, q) -> np.ndarray:
    """Textbook product of the row transforms, written out independently of the factorised chain."""
    t = robot.base.copy()
    for joint, qi in zip(robot.joints, q):
        theta = joint.theta + (qi if joint.revolute else 0.0)
        d = joint.d + (0.0 if joint.revolute else qi)
        if robot.convention == "standard":
            t = t @ rot_z(theta) @ trans(z=d) @ trans(x=joint.a) @ rot_x(joint.alpha)
        else:
            t = t @ trans(x=joint.a) @ rot_x(joint.alpha) @ rot_z(theta) @ trans(z=d)
    return t @ robot.tool


def robots_under_test():
    out = [dhkit.load_robot(name) for name in dhkit.shipped_robots()]
    out += [robot_from_string(random_robot_xml(seed, conv)) for seed in range(6)
            for conv in ("standard", "modified")]
    return out


ROBOTS = robots_under_test()
IDS = [f"{r.name}-{r.convention}" for r in ROBOTS]


def samples(robot, n=25, seed=7):
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, size=(n, robot.n))


def test_random_robots_cover_both_joint_types_and_conventions():
    kinds = {(r.convention, bool(r.revolute.any()), bool((~r.revolute).any())) for r in ROBOTS}
    assert ("standard", True, True) in kinds and ("modified", True, True) in kinds


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_pinocchio_equals_numpy_batch_equals_reference(robot):
    qs = samples(robot)
    batch = robot.fk_batch_transforms(qs)
    for q, t_batch in zip(qs, batch):
        t_ref = reference_fk(robot, q)
        assert np.abs(robot.fk(q) - t_ref).max() < TOL * max(1.0, robot.workspace.reach)
        assert np.abs(t_batch - t_ref).max() < TOL * max(1.0, robot.workspace.reach)
    assert np.allclose(robot.fk_batch(qs), batch[:, :3, 3], atol=0, rtol=0)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_urdf_loads_in_pinocchio_with_same_fk(robot):
    model = pin.buildModelFromXML(robot.to_urdf())
    data = model.createData()
    tool = model.getFrameId("tool")
    assert model.nq == robot.n
    assert [model.names[i] for i in range(1, model.njoints)] == list(robot.joint_names)
    assert np.allclose(model.lowerPositionLimit, robot.lower) and np.allclose(model.upperPositionLimit, robot.upper)
    for q in samples(robot):
        pin.framesForwardKinematics(model, data, q)
        assert np.abs(data.oMf[tool].homogeneous - robot.fk(q)).max() < TOL * max(1.0, robot.workspace.reach)


@pytest.mark.parametrize("robot", ROBOTS[:3] + ROBOTS[3:7], ids=IDS[:7])
def test_urdf_loads_in_placo_with_same_fk(robot, tmp_path):
    placo = pytest.importorskip("placo")
    path = tmp_path / "robot.urdf"
    path.write_text(robot.to_urdf())
    wrapper = placo.RobotWrapper(str(path), 0)
    for q in samples(robot, n=8):
        for name, value in zip(robot.joint_names, q):
            wrapper.set_joint(name, value)
        wrapper.update_kinematics()
        # Placo adds a floating base at the identity: the tool's world placement is the URDF's.
        assert np.abs(wrapper.get_T_world_frame("tool") - robot.fk(q)).max() < 1e-9 * max(1.0, robot.workspace.reach)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_jacobians_match_finite_differences(robot):
    eps = 1e-6
    for q in samples(robot, n=5, seed=3):
        jac = robot.jacobian(q)
        _, jac_batch = robot.position_jacobian_batch(q[None])
        assert np.allclose(jac[:3], jac_batch[0], atol=1e-12 * max(1.0, robot.workspace.reach))
        for i in range(robot.n):
            dq = np.zeros(robot.n)
            dq[i] = eps
            t_plus, t_minus = robot.fk(q + dq), robot.fk(q - dq)
            v = (t_plus[:3, 3] - t_minus[:3, 3]) / (2 * eps)
            assert np.allclose(jac[:3, i], v, atol=1e-6 * max(1.0, robot.workspace.reach))
            # angular part: skew(omega) = dR/dq R^T
            d_r = (t_plus[:3, :3] - t_minus[:3, :3]) / (2 * eps) @ robot.fk(q)[:3, :3].T
            omega = np.array([d_r[2, 1], d_r[0, 2], d_r[1, 0]])
            assert np.allclose(jac[3:, i], omega, atol=1e-6)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_dh_frames_end_at_the_tool_and_chain_the_rows(robot):
    q = samples(robot, n=1)[0]
    frames = robot.dh_frames(q)
    assert frames.shape == (robot.n + 2, 4, 4)
    assert np.allclose(frames[-1], robot.fk(q), atol=1e-9 * max(1.0, robot.workspace.reach))
    assert np.allclose(frames[-1], frames[-2] @ robot.tool, atol=1e-9 * max(1.0, robot.workspace.reach))
    for i, (joint, qi) in enumerate(zip(robot.joints, q)):
        assert np.allclose(frames[i + 1], frames[i] @ joint.transform(qi, robot.convention),
                           atol=1e-9 * max(1.0, robot.workspace.reach))


def test_single_row_transforms_spell_out_each_convention():
    joint = DHJoint("j", "revolute", theta=0.3, d=0.2, a=0.5, alpha=0.7, lower=-1, upper=1, velocity=1)
    q = 0.4
    std = joint.transform(q, "standard")
    mod = joint.transform(q, "modified")
    assert np.allclose(std, rot_z(0.7) @ trans(z=0.2) @ trans(x=0.5) @ rot_x(0.7))
    assert np.allclose(mod, trans(x=0.5) @ rot_x(0.7) @ rot_z(0.7) @ trans(z=0.2))
    assert not np.allclose(std, mod)


def test_pose_and_rpy_round_trip():
    from dhkit.model.dh import matrix_rpy

    rng = np.random.default_rng(0)
    for _ in range(50):
        rpy = rng.uniform([-np.pi, -np.pi / 2 + 1e-3, -np.pi], [np.pi, np.pi / 2 - 1e-3, np.pi])
        t = pose((1, 2, 3), rpy)
        assert np.allclose(pin.rpy.rpyToMatrix(*rpy), t[:3, :3])
        assert np.allclose(pose((1, 2, 3), matrix_rpy(t[:3, :3])), t)


def test_batch_shapes():
    robot = dhkit.load_robot("youbot")
    qs = samples(robot, n=125)
    assert robot.fk_batch(qs).shape == (125, 3)
    assert robot.fk_batch_transforms(qs).shape == (125, 4, 4)
    p, jac = robot.position_jacobian_batch(qs)
    assert p.shape == (125, 3) and jac.shape == (125, 3, 5)
