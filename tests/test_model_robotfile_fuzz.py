"""Property tests (hypothesis) over the robot-file parser: random mutations of the shipped files (bytes
changed, inserted, deleted; attribute values replaced by odd numbers and strings; elements dropped or
repeated). Loading gives a robot or a :class:`~dhkit.errors.DHKitError` (a one-line message naming the
file), never another exception, never a hang. Bounded example counts keep the suite fast."""

from __future__ import annotations

import re
from datetime import timedelta
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dhkit.errors import DHKitError
from dhkit.model.robot import robot_from_string

SHIPPED = {n: (resources.files("dhkit.robots") / f"{n}.xml").read_text() for n in ("knuckle", "scara", "youbot")}
SETTINGS = settings(
    max_examples=150, deadline=timedelta(seconds=5), suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
ODD_VALUES = ["", " ", "nan", "inf", "-inf", "1e300", "-1e300", "1e-320", "0", "-0", "1e999", "0x10", "١٢", "1,5",
              "deg", "rad", "standard", "modified", "revolute", "prismatic", "&amp;", "1 2 3", "1 2", "9" * 400]
ATTR = re.compile(r'="([^"]*)"')


def loads_or_refuses(text: str) -> None:
    try:
        robot = robot_from_string(text, "fuzz.xml")
        robot.fk(robot.home)
    except DHKitError as exc:
        assert str(exc).strip() and "\n" not in str(exc).strip(), str(exc)
        return
    assert robot.n >= 1 and np.all(robot.lower <= robot.upper)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_the_shipped_files_load(name):
    loads_or_refuses(SHIPPED[name])


@SETTINGS
@given(st.sampled_from(sorted(SHIPPED)), st.data())
def test_attribute_values_replaced(name, data):
    text = SHIPPED[name]
    spans = [m.span(1) for m in ATTR.finditer(text)]
    for _ in range(data.draw(st.integers(1, 4))):
        start, end = data.draw(st.sampled_from(spans))
        value = data.draw(st.sampled_from(ODD_VALUES) | st.text(max_size=12).map(lambda s: s.replace('"', "")))
        value = value.replace("<", "").replace("&", "")
        text = text[:start] + value + text[end:]
        spans = [m.span(1) for m in ATTR.finditer(text)]
    loads_or_refuses(text)


@SETTINGS
@given(st.sampled_from(sorted(SHIPPED)), st.lists(st.tuples(st.floats(0, 1), st.integers(0, 2), st.binary(max_size=6)),
                                                   min_size=1, max_size=5))
def test_bytes_changed_inserted_or_deleted(name, edits):
    data = bytearray(SHIPPED[name].encode())
    for where, op, payload in edits:
        i = int(where * (len(data) - 1))
        if op == 0:
            data[i : i + len(payload)] = payload
        elif op == 1:
            data[i:i] = payload
        else:
            del data[i : i + 1 + len(payload)]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    loads_or_refuses(text)


@SETTINGS
@given(st.sampled_from(sorted(SHIPPED)), st.data())
def test_elements_dropped_or_repeated(name, data):
    lines = SHIPPED[name].splitlines(keepends=True)
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(lines) - 1))
        if data.draw(st.booleans()):
            del lines[i]
        else:
            lines.insert(i, lines[i])
        if not lines:
            break
    loads_or_refuses("".join(lines))


def test_an_unknown_encoding_in_the_xml_declaration_is_a_robot_file_error():
    """Found by the fuzzing: expat raised LookupError for ``encoding="nan"``."""
    text = SHIPPED["youbot"]
    assert text.startswith("<?xml")
    bad = re.sub(r'encoding="[^"]*"', 'encoding="nan"', text, count=1)
    if bad == text:
        bad = text.replace("?>", ' encoding="nan"?>', 1)
    with pytest.raises(DHKitError, match="unknown encoding"):
        robot_from_string(bad, "fuzz.xml")
