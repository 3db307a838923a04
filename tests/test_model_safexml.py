"""The one safe XML reader (dhkit.model.safexml) under both its users: robot files and URDF import.

An unknown encoding in the XML declaration and an entity-expansion attack ("billion laughs") are each one
error naming the file and line 1, raised before anything expands, by both readers."""

from __future__ import annotations

from pathlib import Path

import pytest

from dhkit.errors import RobotFileError, URDFImportError
from dhkit.model.robotfile import read_robot_file
from dhkit.model.safexml import read_tree
from dhkit.model.urdf_import import import_urdf

URDF = ('<robot name="two"><link name="a"/><link name="b"/><joint name="ab" type="revolute">'
        '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
        "</joint></robot>")
ROBOT = ('<robot name="one"><kinematics convention="standard" angle="deg" length="m">'
         '<joint name="j" type="revolute" theta="0" d="0" a="0.5" alpha="0" velocity="90"/></kinematics></robot>')


def _robot_file(path: Path):
    return read_robot_file(path)


def _urdf(path: Path):
    return import_urdf(path, "a", "b")


READERS = [pytest.param(_robot_file, ROBOT, RobotFileError, id="robot-file"),
           pytest.param(_urdf, URDF, URDFImportError, id="urdf")]
LAUGHS = "".join(f'<!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10))  # 10^9 "lol" expanded


@pytest.mark.parametrize("read, body, error", READERS)
def test_a_well_formed_file_reads(tmp_path, read, body, error):
    path = tmp_path / "ok.xml"
    path.write_text('<?xml version="1.0" encoding="utf-8"?>\n' + body, encoding="utf-8")
    read(path)  # no error: the readers are the same on good input


@pytest.mark.parametrize("read, body, error", READERS)
def test_an_unknown_encoding_is_one_line_naming_the_file(tmp_path, read, body, error):
    path = tmp_path / "odd.xml"
    path.write_text('<?xml version="1.0" encoding="klingon-8"?>\n' + body, encoding="utf-8")
    with pytest.raises(error) as info:
        read(path)
    message = str(info.value)
    assert message.startswith(f"{path}:1: the XML declaration names an unknown encoding") and "use UTF-8" in message
    assert "\n" not in message and type(info.value) is error


@pytest.mark.parametrize("read, body, error", READERS)
def test_an_entity_expansion_attack_is_refused_before_it_expands(tmp_path, read, body, error):
    path = tmp_path / "laughs.xml"
    bomb = body.replace('name="', 'name="&l9;', 1)
    path.write_text(f'<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY l0 "lol">{LAUGHS}]>\n{bomb}', encoding="utf-8")
    with pytest.raises(error) as info:
        read(path)
    assert str(info.value).startswith(f"{path}:2: document type declarations are not allowed")
    assert "lol" not in str(info.value)  # refused at the DOCTYPE, before any entity


def test_an_entity_without_a_declaration_is_not_well_formed():
    # no DTD, so no entity is defined: a reference cannot pull anything in
    with pytest.raises(RobotFileError, match=r"x.xml:1: not well-formed XML: undefined entity"):
        read_tree(b'<robot name="&l9;"/>', "x.xml")
