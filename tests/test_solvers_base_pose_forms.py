"""Orientation targets in every form (3x3, 4x4, quaternion x-y-z-w, Pinocchio SE3, rpy) give the same answer,
a quaternion target at the roll-pitch-yaw singularity is solved to 1e-5 rad, and ``ik --targets`` reads
quaternion columns."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.model.dh import matrix_rpy, rpy_matrix
from dhkit.model.rotation import as_rotation, matrix_quaternion, quaternion_matrix
from dhkit.reports.pose import rotation_angle
from dhkit.solvers import make_solver
from dhkit_cli.main import app


@pytest.fixture(scope="module")
def ur5e():
    return dhkit.load_robot("ur5e")


def _solver(robot):
    s = make_solver("memetic", robot, tolerance=1e-5, orientation_tolerance=1e-5, time_limit=0.05)
    s.prepare()
    return s


def test_quaternion_round_trip_is_exact_everywhere():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        r = quaternion_matrix(q)
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-14) and np.linalg.det(r) == pytest.approx(1.0)
        back = matrix_quaternion(r)
        assert np.allclose(back, np.sign(q[3]) * q / np.linalg.norm(q), atol=1e-12)
    assert np.allclose(quaternion_matrix([0, 0, np.sin(0.25), np.cos(0.25)]), rpy_matrix(0, 0, 0.5))


def test_bad_orientations_are_clear_errors():
    with pytest.raises(InvalidParameterError, match="not a rotation matrix"):
        as_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidParameterError, match="non-zero norm"):
        as_rotation([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidParameterError, match="expected"):
        as_rotation(np.ones(5))
    with pytest.raises(InvalidParameterError, match="last row"):
        as_rotation(np.ones((4, 4)))


def test_the_same_pose_in_each_form_gives_the_same_answer(ur5e):
    import pinocchio as pin

    q_true = ur5e.lower + np.array([0.3, 0.6, 0.45, 0.7, 0.2, 0.55]) * (ur5e.upper - ur5e.lower)
    t = ur5e.fk(q_true)
    p, r = t[:3, 3], t[:3, :3]
    forms = {"matrix": dict(rotation=r), "transform": dict(rotation=t),
             "quaternion": dict(rotation=matrix_quaternion(r)), "se3": dict(rotation=pin.SE3(r, p)),
             "rpy": dict(rpy=matrix_rpy(r))}
    s = _solver(ur5e)
    answers = {}
    for name, kw in forms.items():
        s.reset()
        res = s.position(p, q_seed=ur5e.home, **kw)
        assert res.success, (name, res.error, res.orientation_error)
        answers[name] = res.q
    for name in ("pose4x4", "pose_se3"):  # a full pose as the target itself
        s.reset()
        res = s.position(t if name == "pose4x4" else pin.SE3(r, p), q_seed=ur5e.home)
        assert res.success and res.orientation_error is not None
        answers[name] = res.q
    first = answers["matrix"]
    for name, q in answers.items():
        assert np.allclose(q, first, atol=1e-9), name
    with pytest.raises(InvalidParameterError, match="one orientation"):
        s.position(p, rpy=(0, 0, 0), rotation=r)
    with pytest.raises(InvalidParameterError, match="one orientation"):
        s.position(t, rotation=r)


def test_a_quaternion_target_at_the_rpy_singularity_is_solved(ur5e):
    s = _solver(ur5e)
    rng = np.random.default_rng(11)
    r = rpy_matrix(0.4, np.pi / 2, -1.1)  # pitch = 90 degrees: roll and yaw are one angle
    solved = 0
    for _ in range(5):  # a reachable position with exactly that orientation: FK of an IK answer
        res = s.position(rng.uniform(-0.4, 0.4, 3) + [0, 0, 0.3], rotation=matrix_quaternion(r), q_seed=ur5e.home)
        placed = ur5e.fk(res.q)
        if rotation_angle(r.T @ placed[:3, :3]) > 1e-5:
            continue  # that position cannot be reached with the orientation: try another
        target = matrix_quaternion(r)
        res2 = s.position(placed[:3, 3], rotation=target, q_seed=ur5e.home)
        assert res2.success and res2.orientation_error <= 1e-5
        assert rotation_angle(r.T @ ur5e.fk(res2.q)[:3, :3]) <= 1e-5
        solved += 1
    assert solved >= 1


def test_ik_targets_reads_quaternion_columns(ur5e, tmp_path):
    q_true = ur5e.lower + np.array([0.3, 0.6, 0.45, 0.7, 0.2, 0.55]) * (ur5e.upper - ur5e.lower)
    t = ur5e.fk(q_true)
    x, y, z, w = map(float, matrix_quaternion(t[:3, :3]))
    csv = tmp_path / "poses.csv"
    # the scalar last; a non-unit quaternion is normalised
    row = ",".join(repr(float(v)) for v in (*t[:3, 3], 2 * x, 2 * y, 2 * z, 2 * w))
    csv.write_text(f"x,y,z,qx,qy,qz,qw\n{row}\n")
    out = CliRunner().invoke(app, ["ik", "ur5e", "--targets", str(csv), "--solver", "memetic", "--tolerance",
                                   "1e-5", "--json", "--no-reference"])
    assert out.exit_code == 0, out.output
    (rec,) = json.loads(out.stdout)
    assert rec["orientation_error"] <= 1e-4 and rec["error"] <= 1e-5
    assert np.allclose(rec["target_quaternion"], [x, y, z, w], atol=1e-12)
    csv.write_text("x,y,z,qx,qy,qz,qw\n0.3,0,0.3,0,0,0,0\n")
    out = CliRunner().invoke(app, ["ik", "ur5e", "--targets", str(csv), "--no-reference"])
    assert out.exit_code == 1 and "poses.csv:2" in out.output and "quaternion" in out.output
    csv.write_text("x,y,z,qx,qy,qz\n0.3,0,0.3,0,0,0\n")
    out = CliRunner().invoke(app, ["ik", "ur5e", "--targets", str(csv), "--no-reference"])
    assert out.exit_code == 1 and "qx,qy,qz,qw" in out.output
