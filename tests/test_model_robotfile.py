"""Bad robot files are refused with one clear error naming file, line, field and what is valid."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

import dhkit
from dhkit.errors import DHKitError, RobotFileError, RobotNotFoundError
from dhkit.model.robotfile import parse_robot, read_robot_file

GOOD_JOINT = '<joint name="j1" type="revolute" theta="0" d="0.1" a="0.2" alpha="0" min="-90" max="90" velocity="30"/>'


def doc(joints: str = GOOD_JOINT, kin_attrs: str = 'convention="standard" angle="deg" length="m"',
        extra: str = "") -> str:
    return textwrap.dedent(f"""\
        <robot name="t">
          <kinematics {kin_attrs}>
            {joints}
          </kinematics>
          {extra}
        </robot>
        """)


def error_of(text: str, path: str = "bad.xml") -> RobotFileError:
    with pytest.raises(RobotFileError) as info:
        parse_robot(text, path)
    assert isinstance(info.value, DHKitError)
    assert "\n" not in str(info.value)
    return info.value


def test_good_document_parses():
    spec = parse_robot(doc())
    assert spec.joints[0].a == 0.2 and np.isclose(spec.joints[0].upper, np.pi / 2)


@pytest.mark.parametrize("joint, field, words", [
    (GOOD_JOINT.replace(' a="0.2"', ""), "joint.a", "missing required attribute 'a'"),
    (GOOD_JOINT.replace('velocity="30"', 'velocity="30" speed="3"'), "joint.speed", "unknown attribute"),
    (GOOD_JOINT.replace('"revolute"', '"spherical"'), "joint.type", "valid: revolute, prismatic"),
    (GOOD_JOINT.replace('min="-90" max="90"', 'min="90" max="-90"'), "joint.min", "greater than max"),
    (GOOD_JOINT.replace('d="0.1"', 'd="nan"'), "joint.d", "not a finite number"),
    (GOOD_JOINT.replace('d="0.1"', 'd="inf"'), "joint.d", "not a finite number"),
    (GOOD_JOINT.replace('d="0.1"', 'd="1e999"'), "joint.d", "not a finite number"),
    (GOOD_JOINT.replace('d="0.1"', 'd="ten"'), "joint.d", "not a number"),
    (GOOD_JOINT.replace('velocity="30"', 'velocity="0"'), "joint.velocity", "must be positive"),
    (GOOD_JOINT.replace('"revolute"', '"prismatic"').replace(' min="-90" max="90"', ""), "joint.min",
     "needs length limits"),
    (GOOD_JOINT.replace(' max="90"', ""), "joint.max", "only one of"),
    (GOOD_JOINT + GOOD_JOINT, "joint.name", "duplicate joint name 'j1' (first on line 3)"),
    ("", "kinematics", "has no <joint>"),
    ("<link/>", "link", "unknown element <link>"),
])
def test_bad_joint_rows(joint, field, words):
    err = error_of(doc(joint))
    assert err.field == field
    assert words in str(err)
    assert err.line == 3 or field == "kinematics" and err.line == 2
    assert str(err).startswith(f"bad.xml:{err.line}: {field}: ")


@pytest.mark.parametrize("attrs, field, words", [
    ('convention="dh" angle="deg" length="m"', "kinematics.convention", "valid: standard, modified"),
    ('angle="deg" length="m"', "kinematics.convention", "missing required attribute 'convention'"),
    ('convention="standard" angle="grad" length="m"', "kinematics.angle", "valid: deg, rad"),
    ('convention="standard" angle="deg" length="inch"', "kinematics.length", "valid: m, mm"),
])
def test_bad_kinematics_attributes(attrs, field, words):
    err = error_of(doc(kin_attrs=attrs))
    assert (err.field, err.line) == (field, 2) and words in str(err)


def test_bad_end_effector_attachment_lists_valid_names():
    ee = '<end_effector name="w" attach="nowhere"><joint name="r" type="prismatic" theta="0" d="0" a="0" ' \
         'alpha="0" min="0" max="1" velocity="1"/></end_effector>'
    err = error_of(doc(extra=ee))
    assert err.field == "end_effector.attach" and "valid: tool, j1" in str(err)


def test_sub_chain_joint_names_must_not_clash_with_the_arm():
    ee = '<end_effector name="w"><joint name="j1" type="prismatic" theta="0" d="0" a="0" ' \
         'alpha="0" min="0" max="1" velocity="1"/></end_effector>'
    assert "duplicate joint name 'j1'" in str(error_of(doc(extra=ee)))


def test_bad_placement_vectors():
    err = error_of(doc('<base xyz="1 2" rpy="0 0 0"/>' + GOOD_JOINT))
    assert err.field == "base.xyz" and "expected 3" in str(err)


def test_not_xml_and_wrong_root():
    assert "not well-formed" in str(error_of("<robot name='x'><kinematics>"))
    assert "expected <robot>" in str(error_of("<urdf/>"))
    assert "missing <kinematics>" in str(error_of("<robot name='x'/>"))


def test_external_entity_cannot_read_local_files(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOPSECRET")
    text = (f'<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY x SYSTEM "file://{secret}">]>'
            f'<robot name="&x;"><kinematics convention="standard" angle="deg" length="m">{GOOD_JOINT}'
            "</kinematics></robot>")
    err = error_of(text)
    assert "not allowed" in str(err) and "TOPSECRET" not in str(err)


def test_entity_expansion_bomb_is_refused_quickly():
    lol = "".join(f'<!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10))
    text = f'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY l0 "lol">{lol}]><robot name="&l9;"/>'
    assert "not allowed" in str(error_of(text))


def test_oversized_file_is_refused_before_parsing(tmp_path):
    big = tmp_path / "big.xml"
    big.write_bytes(b"<robot>" + b" " * (2 << 20) + b"</robot>")
    with pytest.raises(RobotFileError, match="limited to"):
        read_robot_file(big)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(RobotNotFoundError, match="shipped: .*knuckle, .*scara, .*youbot"):
        dhkit.load_robot("no_such_robot")
    with pytest.raises(RobotNotFoundError):
        dhkit.load_robot(tmp_path / "missing.xml")


def test_error_names_the_real_path(tmp_path):
    path = tmp_path / "mine.xml"
    path.write_text(doc(GOOD_JOINT.replace('"revolute"', '"twist"')))
    with pytest.raises(RobotFileError) as info:
        dhkit.load_robot(path)
    assert str(info.value).startswith(f"{path}:3: joint.type: 'twist' is not valid")


def test_shipped_robots_load_by_name_and_by_file_name():
    for name in dhkit.shipped_robots():
        assert dhkit.load_robot(name).name == name
        assert dhkit.load_robot(f"{name}.xml").name == name


def test_modified_convention_and_radians_and_revolute_default_limits():
    text = doc('<joint name="j" type="revolute" theta="0" d="0" a="1" alpha="0" velocity="1"/>',
               'convention="modified" angle="rad" length="mm"')
    spec = parse_robot(text)
    assert spec.convention == "modified" and spec.joints[0].a == 1e-3
    assert np.isclose(spec.joints[0].lower, -np.pi) and np.isclose(spec.joints[0].upper, np.pi)


def test_the_documented_example_loads():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "robot-format.md").read_text()
    xml = text.split("```xml\n", 1)[1].split("```", 1)[0]
    robot = dhkit.robot_from_string(xml, "docs/robot-format.md")
    assert robot.joint_names == ("shoulder", "elbow", "lift") and robot.end_effector.joint_names == ("finger",)
    # base 100 mm + d1 250 mm, lift at 0, tool 40 mm down (the elbow's alpha = 180 turns z over)
    assert np.allclose(robot.position([0, 0, 0]), [0.7, 0, 0.31])


# ---- issue 15: misplaced elements, absurd lengths, revolute limits in the wrong unit -------------------
@pytest.mark.parametrize("inner, outer_tag", [
    (f"<joint {GOOD_JOINT[7:-2]}>\n  {GOOD_JOINT.replace('j1', 'j2')}\n</joint>", "joint"),
    ('<tool xyz="0 0 0.1">\n  <joint name="x" type="revolute" theta="0" d="0" a="0" alpha="0" velocity="1"/>\n</tool>',
     "tool"),
])
def test_an_element_nested_in_a_joint_or_tool_is_refused_with_its_line(inner, outer_tag):
    body = GOOD_JOINT.replace("j1", "j0") + "\n    " + inner
    err = error_of(doc(body))
    assert err.line == 5 and err.field == "joint"  # the nested <joint>, on the line after its parent's
    assert f"misplaced inside <{outer_tag}>" in str(err) and str(err).startswith("bad.xml:5:")


def test_an_element_inside_description_is_refused():
    err = error_of(doc(extra="<description>arm <joint/></description>"))
    assert "misplaced inside <description>" in str(err)


@pytest.mark.parametrize("attrs, field", [
    ('d="1e300" a="1e300"', "joint.d"),
    ('d="0" a="-2e4"', "joint.a"),
])
def test_lengths_beyond_10_km_are_refused(attrs, field):
    joint = GOOD_JOINT.replace('d="0.1" a="0.2"', attrs)
    err = error_of(doc(joint))
    assert err.field == field and "lengths are limited to 10000 m" in str(err)


def test_length_bound_holds_in_millimetres_and_for_offsets_and_prismatic_limits():
    mm = 'convention="standard" angle="deg" length="mm"'
    assert parse_robot(doc(GOOD_JOINT.replace('d="0.1"', 'd="9999000"'), mm)).joints[0].d == pytest.approx(9999.0)
    assert error_of(doc(GOOD_JOINT.replace('d="0.1"', 'd="2e7"'), mm)).field == "joint.d"
    slide = '<joint name="s" type="prismatic" theta="0" d="0" a="0" alpha="0" min="0" max="1e5" velocity="1"/>'
    assert error_of(doc(slide)).field == "joint.max"
    assert error_of(doc('<base xyz="0 0 1e300"/>' + GOOD_JOINT)).field == "base.xyz"


def test_revolute_limits_beyond_two_turns_are_refused_and_the_unit_is_suggested():
    rad = 'convention="standard" angle="rad" length="m"'
    err = error_of(doc(GOOD_JOINT, rad))  # min="-90" max="90" read as radians: 14 turns
    assert err.field == "joint.min" and "720 deg" in str(err) and 'angle="deg"' in str(err)
    assert parse_robot(doc(GOOD_JOINT.replace('min="-90" max="90"', 'min="-360" max="360"'))).joints[0].upper == \
        pytest.approx(2 * np.pi)  # a full turn either way (the SCARA's wrist) is fine
    assert parse_robot(doc(GOOD_JOINT.replace('min="-90" max="90"', 'min="-400" max="400"'))).joints[0].upper == \
        pytest.approx(np.radians(400))  # the IRB 120's axis 6
    err = error_of(doc(GOOD_JOINT.replace('min="-90" max="90"', 'min="-800" max="90"')))
    assert "did the file mean" not in str(err)  # already in degrees: no unit hint


def test_every_shipped_robot_is_within_the_bounds():
    for name in dhkit.shipped_robots():
        dhkit.load_robot(name)


def test_the_model_fingerprint_is_the_protocols():
    from dhkit.model.fingerprint import fingerprint
    from dhkit.net.protocol import robot_fingerprint

    for name in dhkit.shipped_robots():
        robot = dhkit.load_robot(name)
        assert fingerprint(robot.spec) == robot_fingerprint(robot) and len(fingerprint(robot.spec)) == 16
