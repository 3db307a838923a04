"""URDF import: the project's own URDF export round-trips, real URDFs written elsewhere import with the
same FK, random axes and origins too, and every refusal names the joint or link."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit.model.urdf_import import URDFImportError, check_against_urdf, import_urdf
from dhkit_cli.main import app

DATA = Path(__file__).parent / "data"
runner = CliRunner()


def fk_close(a, b, qs, tol=1e-9):
    ta, tb = a.fk_batch_transforms(qs), b.fk_batch_transforms(qs)
    return np.abs(ta - tb).max() < tol


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.parametrize("name", dhkit.shipped_robots())
def test_round_trip_of_our_own_export(name, convention):
    robot = dhkit.load_robot(name)
    res = import_urdf(robot.to_urdf(), "base_link", "tool", convention)
    back = res.robot
    assert back.convention == convention and back.joint_names == robot.joint_names
    assert np.allclose(back.lower, robot.lower) and np.allclose(back.upper, robot.upper)
    assert np.allclose(back.velocity_limit, robot.velocity_limit)
    assert [j.type for j in back.joints] == [j.type for j in robot.joints]
    qs = np.random.default_rng(1).uniform(robot.lower, robot.upper, size=(50, robot.n))
    assert fk_close(back, robot, qs)
    assert res.position_error < 1e-9 and res.orientation_error < 1e-9 and not res.warnings


def test_kukas_iiwa_urdf_imports_with_its_dh_lengths_and_limits():
    path = DATA / "lbr_iiwa_14_r820.urdf"
    res = import_urdf(path, "base_link", "tool0", "standard")
    r = res.robot
    assert r.n == 7 and r.joint_names == tuple(f"joint_a{i}" for i in range(1, 8))
    # the D-H lengths are KUKA's: 0.36, 0.42, 0.4 and the flange 0.126 (the URDF's 0.436 mm CAD offsets
    # are kept as a-values, not lost)
    assert sorted(round(j.d, 6) for j in r.joints if abs(j.d) > 1e-6) == [0.126, 0.36, 0.4, 0.42]
    assert sorted(round(abs(j.a), 8) for j in r.joints if abs(j.a) > 1e-9) == [0.00043624, 0.00043624]
    assert np.allclose(np.degrees(r.upper), [170, 120, 170, 120, 170, 120, 175], atol=0.02)
    assert np.allclose(r.velocity_limit, [1.4834, 1.4834, 1.7452, 1.3089, 2.2688, 2.356, 2.356])
    # an independent check (not the importer's own): a different seed and many more samples
    pos, rot = check_against_urdf(r, path.read_bytes(), "base_link", "tool0", r.joint_names, samples=500, seed=9)
    assert pos < 1e-12 and rot < 1e-9
    # the importer's result agrees with the shipped datasheet model to the URDF's CAD offsets
    shipped = dhkit.load_robot("iiwa14")
    q = np.random.default_rng(2).uniform(shipped.lower, shipped.upper, size=(20, 7))
    assert np.abs(r.fk_batch(q) - shipped.fk_batch(q)).max() < 1e-3


def test_puma_urdf_without_speeds_warns_and_still_matches():
    path = DATA / "puma560_robot.urdf"
    for convention in ("standard", "modified"):
        res = import_urdf(path, "link1", "link7", convention)
        assert res.robot.n == 6 and res.position_error < 1e-9
        assert len(res.warnings) == 6 and "no positive velocity limit" in res.warnings[0]


def test_kinovas_gen3_urdf_with_continuous_joints():
    path = DATA / "GEN3-7DOF-NOVISION_FOR_URDF_ARM_V12.urdf"
    res = import_urdf(path, "base_link", "end_effector_link", "standard")
    assert res.robot.n == 7 and res.position_error < 1e-9 and res.orientation_error < 1e-9
    assert sorted(w.split("'")[1] for w in res.warnings) == ["joint_1", "joint_3", "joint_5", "joint_7"]
    assert np.degrees(res.robot.upper[0]) == pytest.approx(180) and res.robot.upper[1] == pytest.approx(2.24)
    # the imported chain and the shipped Gen3 (the user guide's D-H) agree to the URDF's rounding
    shipped = dhkit.load_robot("gen3")
    q = np.random.default_rng(5).uniform(shipped.lower, shipped.upper, size=(20, 7))
    assert np.abs(res.robot.fk_batch(q) - shipped.fk_batch(q)).max() < 1e-3


def test_abbs_irb120_urdf_imports_to_the_shipped_table():
    res = import_urdf(DATA / "irb120_3_58.urdf", "base_link", "tool0", "standard")
    shipped = dhkit.load_robot("irb120")
    q = np.random.default_rng(6).uniform(shipped.lower, shipped.upper, size=(50, 6))
    assert fk_close(res.robot, shipped, q, 1e-12)
    assert sorted(round(abs(j.a), 6) for j in res.robot.joints) == sorted(abs(j.a) for j in shipped.joints)


def _random_urdf(seed: int, n: int = 6, parallel: bool = False) -> str:
    """A chain with random (or partly parallel and intersecting) axes and origins, fixed joints between."""
    rng = np.random.default_rng(seed)
    parts = ['<robot name="rand">', '<link name="l0"/>']
    for i in range(n):
        xyz = rng.normal(size=3) * 0.3
        rpy = rng.uniform(-np.pi, np.pi, 3)
        axis = rng.normal(size=3)
        if parallel and i % 2:
            rpy, axis = np.zeros(3), np.array([0, 0, 1.0])
            if i % 4 == 3:
                xyz = np.zeros(3)  # intersecting the previous axis
        kind = ["revolute", "prismatic", "continuous"][i % 3]
        limit = '<limit lower="-1.5" upper="2" velocity="0.7" effort="1"/>' if kind != "continuous" else ""
        origin = f'<origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>'
        parts.append(f'<link name="l{i + 1}"/><joint name="j{i + 1}" type="{kind}"><parent link="l{i}"/>'
                     f'<child link="l{i + 1}"/>{origin}<axis xyz="{" ".join(map(str, axis))}"/>{limit}</joint>')
    parts.append(f'<link name="tip"/><joint name="tipfix" type="fixed"><parent link="l{n}"/><child link="tip"/>'
                 '<origin xyz="0.1 -0.2 0.05" rpy="0.3 0.2 0.1"/></joint></robot>')
    return "".join(parts)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_random_axes_and_origins(seed, convention):
    text = _random_urdf(seed, parallel=seed % 2 == 1)
    res = import_urdf(text, "l0", "tip", convention)
    assert res.position_error < 1e-9 and res.orientation_error < 1e-9
    assert [j.type for j in res.robot.joints] == ["revolute", "prismatic", "revolute"] * 2
    assert any("continuous" in w for w in res.warnings)
    assert np.degrees(res.robot.upper[2]) == pytest.approx(180)


CHAIN = ('<robot name="t"><link name="a"/><link name="b"/><link name="c"/><link name="side"/>'
         '<joint name="ab" type="{t}"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>{extra}'
         '<limit lower="-1" upper="1" velocity="1"/></joint>'
         '<joint name="bc" type="revolute"><parent link="b"/><child link="c"/><origin xyz="1 0 0"/>'
         '<limit lower="-1" upper="1" velocity="1"/></joint>'
         '<joint name="as" type="fixed"><parent link="a"/><child link="side"/></joint></robot>')


@pytest.mark.parametrize("kind, extra, base, tip, words", [
    ("revolute", "", "a", "nope", "unknown tip link 'nope'"),
    ("revolute", "", "zz", "c", "unknown base link 'zz'"),
    ("revolute", "", "side", "c", "tip link 'c' is not below base link 'side'"),
    ("floating", "", "a", "c", "joint 'ab' is floating"),
    ("planar", "", "a", "c", "joint 'ab' is planar"),
    ("revolute", '<mimic joint="bc"/>', "a", "c", "joint 'ab' mimics another joint"),
    ("spherical", "", "a", "c", "joint 'ab' has type 'spherical'"),
    ("revolute", "", "a", "side", "no moving joint between 'a' and 'side'"),
])
def test_refusals_name_the_joint_or_link(kind, extra, base, tip, words):
    with pytest.raises(URDFImportError, match=words.replace("(", r"\(")):
        import_urdf(CHAIN.format(t=kind, extra=extra), base, tip)


def test_entities_and_doctypes_are_refused():
    bomb = '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaa">]><robot name="x">&a;</robot>'
    with pytest.raises(URDFImportError, match="document type declarations are not allowed"):
        import_urdf(bomb, "a", "b")
    with pytest.raises(URDFImportError, match=r"<urdf>:1: not well-formed"):
        import_urdf("<robot", "a", "b")


def test_importing_a_dhkit_robot_file_as_urdf_says_what_it_is(tmp_path):
    from importlib import resources

    path = tmp_path / "youbot.xml"
    path.write_bytes(resources.files("dhkit.robots").joinpath("youbot.xml").read_bytes())
    with pytest.raises(URDFImportError) as exc:
        import_urdf(path, base="base", tip="tip")
    assert "not a URDF (this is a dhkit robot file" in str(exc.value) and str(path) in str(exc.value)


def test_cli_writes_a_loadable_file_and_prints_the_check(tmp_path):
    out = tmp_path / "iiwa.xml"
    result = runner.invoke(app, ["import", str(DATA / "lbr_iiwa_14_r820.urdf"), "--base", "base_link",
                                 "--tip", "tool0", "--convention", "modified", "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["position_error"] < 1e-9 and data["joints"][0] == "joint_a1"
    robot = dhkit.load_robot(out)
    assert robot.convention == "modified" and robot.n == 7 and "FK checked against the URDF" in robot.source
    fk = runner.invoke(app, ["fk", str(out), "0", "0", "0", "0", "0", "0", "0", "--json"])
    assert json.loads(fk.output)["position"] == pytest.approx([0, 0, 1.306], abs=1e-6)


def test_cli_errors_are_one_line(tmp_path):
    result = runner.invoke(app, ["import", str(DATA / "lbr_iiwa_14_r820.urdf"), "--base", "base_link",
                                 "--tip", "link_99", "-o", str(tmp_path / "x.xml")])
    assert result.exit_code == 1 and "unknown tip link 'link_99'" in result.output
    assert not (tmp_path / "x.xml").exists()
    result = runner.invoke(app, ["import", str(DATA / "lbr_iiwa_14_r820.urdf"), "--base", "base_link",
                                 "--tip", "tool0", "--convention", "craig", "-o", str(tmp_path / "x.xml")])
    assert result.exit_code == 2 and "standard or modified" in result.output


# ---- vendor files as published (issue 19 item 4) --------------------------------------------------------
def _tilted_gen3_lite(tilt: float) -> str:
    """Kinova's Gen3 lite with J2's rounded roll (-3.1416) replaced by pi tilted by ``tilt`` [rad]."""
    text = (DATA / "GEN3-LITE.urdf").read_text()
    assert text.count('rpy="-3.1416 0 0"') == 1
    return text.replace('rpy="-3.1416 0 0"', f'rpy="{-np.pi + tilt!r} 0 0"')


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_kinovas_gen3_lite_with_rounded_rpy_imports_and_says_what_it_costs(convention):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = import_urdf(DATA / "GEN3-LITE.urdf", "BASE", "DUMMY", convention)
    assert res.robot.n == 6 and res.joint_names == ("J0", "J1", "J2", "J3", "J4", "J5")
    (warning,) = [w for w in res.warnings if "parallel" in w]
    assert "'J1' and 'J2' (7.3e-06 rad from parallel)" in warning and "rounded rpy?" in warning
    # 3.1416 is pi + 7.3e-6: the D-H chain (J1 || J2 exactly) is that far off in orientation, and the
    # ~0.5 m arm about 0.5 m * 7.3e-6 in position; the warning states it
    assert 7.0e-6 < res.orientation_error < 7.6e-6 and 1e-6 < res.position_error < 5e-6
    assert f"{res.position_error:.2g} m" in warning
    assert max(abs(j.d) for j in res.robot.joints) < 0.3  # no 38 km offset
    # independently: another seed and more samples
    pos, rot = check_against_urdf(res.robot, (DATA / "GEN3-LITE.urdf").read_bytes(), "BASE", "DUMMY",
                                  res.joint_names, samples=500, seed=7)
    assert pos < 5e-6 and rot < 7.6e-6


@pytest.mark.parametrize("tilt", [1e-5, 1e-7, 1e-8, 1e-9])
def test_axes_tilted_within_the_tolerance_are_taken_as_parallel(tilt):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = import_urdf(_tilted_gen3_lite(tilt), "BASE", "DUMMY")
    assert res.orientation_error == pytest.approx(tilt, rel=0.05, abs=1e-11)
    assert res.position_error < 0.6 * tilt + 1e-11
    assert any("taken as parallel" in w for w in res.warnings)


def test_an_exact_pi_gives_no_warning_and_no_deviation():
    res = import_urdf(_tilted_gen3_lite(0.0), "BASE", "DUMMY")
    assert res.position_error < 1e-9 and not any("parallel" in w for w in res.warnings)


@pytest.mark.parametrize("tilt, tol, words", [
    (1e-3, 1e-4, r"joints 'J1' and 'J2': axes 0.001 rad from parallel, so their common normal lies 280 m"),
    (3e-4, 1e-4, r"rounded rpy \(3.1416 for pi\)\? Axes within --parallel-tol \(0.0001 rad\)"),
    (5e-3, 1e-2, r"more than the 0.001 m and rad allowed where axes are taken as parallel \(joints 'J1' and "
                 r"'J2' \(0.005 rad from parallel\): rounded rpy\?\)"),
])
def test_refused_near_parallel_axes_say_why(tilt, tol, words):
    with pytest.raises(URDFImportError, match=words):
        import_urdf(_tilted_gen3_lite(tilt), "BASE", "DUMMY", parallel_tol=tol)


def test_a_larger_tolerance_takes_a_small_tilt_as_parallel():
    res = import_urdf(_tilted_gen3_lite(3e-4), "BASE", "DUMMY", parallel_tol=1e-3)
    assert res.orientation_error == pytest.approx(3e-4, rel=0.05)


def test_rethinks_sawyer_where_joints_and_links_share_names():
    # 'right_hand' is a fixed joint and its child link; 'base' the root link
    res = import_urdf(DATA / "sawyer.urdf", "base", "right_hand", "standard")
    assert res.joint_names == tuple(f"right_j{i}" for i in range(7))
    assert res.position_error < 1e-9 and res.orientation_error < 1e-9
    assert res.robot.upper[6] == pytest.approx(4.7124) and res.robot.velocity_limit[0] == pytest.approx(1.74)
    # the head_pan joint hangs off right_l0 and is not in the chain
    pos, rot = check_against_urdf(res.robot, (DATA / "sawyer.urdf").read_bytes(), "base", "right_hand",
                                  res.joint_names, samples=300, seed=3)
    assert pos < 1e-9 and rot < 1e-9


def test_a_revolute_joint_without_limit_imports_with_a_warning():
    text = (DATA / "GEN3-LITE.urdf").read_text().replace(
        '<limit lower="-2.67" upper="2.67" effort="7" velocity="0.35" />', "", 1)
    res = import_urdf(text, "BASE", "DUMMY")
    assert "joint 'J3' has no <limit lower upper>: limited to +-180 deg" in res.warnings
    assert np.degrees(res.robot.upper[3]) == pytest.approx(180) and res.position_error < 5e-6


def test_what_pinocchios_parser_refuses_is_one_line():
    text = CHAIN.format(t="revolute", extra="")
    with pytest.raises(URDFImportError, match=r"<urdf>:1: link.name: link 'c' is declared twice"):
        import_urdf(text.replace('<link name="side"/>', '<link name="c"/>'), "a", "c")
    # a joint off the chain naming a link that does not exist: the chain is fine, urdfdom refuses
    with pytest.raises(URDFImportError) as info:
        import_urdf(text.replace('<parent link="a"/><child link="side"/>', '<parent link="a"/><child link="x"/>'),
                    "a", "c", path="t.urdf")
    assert str(info.value) == ("t.urdf: Pinocchio's URDF parser (urdfdom) refuses the file: The XML stream "
                               "does not contain a valid URDF model.")


def test_cli_import_and_urdf_create_the_output_folder(tmp_path):
    out = tmp_path / "new" / "deeper" / "lite.xml"
    result = runner.invoke(app, ["import", str(DATA / "GEN3-LITE.urdf"), "--base", "BASE", "--tip", "DUMMY",
                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "taken as parallel" in result.output and dhkit.load_robot(out).n == 6
    result = runner.invoke(app, ["import", str(DATA / "GEN3-LITE.urdf"), "--base", "BASE", "--tip", "DUMMY",
                                 "-o", str(out), "--parallel-tol", "0.1"])
    assert result.exit_code == 1 and "--parallel-tol 0.1: valid is 0 to 0.01 rad" in result.output
    result = runner.invoke(app, ["urdf", "youbot", "-o", str(tmp_path / "u" / "youbot.urdf")])
    assert result.exit_code == 0 and (tmp_path / "u" / "youbot.urdf").read_text().startswith("<?xml")
    (tmp_path / "afile").write_text("x")
    result = runner.invoke(app, ["import", str(DATA / "GEN3-LITE.urdf"), "--base", "BASE", "--tip", "DUMMY",
                                 "-o", str(tmp_path / "afile" / "lite.xml")])
    assert result.exit_code == 1 and f"{tmp_path / 'afile'} is a file, not a folder" in result.output.replace("\n", "")
