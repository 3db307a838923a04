"""Scripted input paths (circle, line, figure 8, CSV) and the tool paths they should produce."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.control import Controller, Mapping, SimulatedActuators
from dhkit.control.mapping import dexterous_configuration
from dhkit.devices.script import ScriptFileError, make_path, read_csv_path, suggested_period
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import make_solver


@pytest.mark.parametrize("kind", ["circle", "line", "figure8"])
def test_paths_stay_in_the_unit_cube_and_derivative_is_consistent(kind):
    path = make_path(kind, radius=0.8, period=4.0)
    t = np.linspace(0, 8, 401)
    pts = np.array([path.point(x) for x in t])
    der = np.array([path.derivative(x) for x in t])
    assert np.all(np.abs(pts) <= 1) and np.all(np.abs(der) <= 1)
    # dp/dphi by central differences, phi = 2 pi t / period
    h = 1e-5
    fd = np.array([(path.point(x + h) - path.point(x - h)) / (2 * h) * 4.0 / (2 * np.pi) for x in t])
    np.testing.assert_allclose(der, fd, atol=1e-6)


def test_circle_has_its_radius():
    path = make_path("circle", radius=0.3)
    r = [np.linalg.norm(path.point(t)) for t in np.linspace(0, 8, 50)]
    np.testing.assert_allclose(r, 0.3)
    assert path(0.0).mode == "position"
    assert make_path("circle", mode="velocity")(0.0).axes.tolist() == pytest.approx([0.0, 0.25, 0.0])


def test_bad_names():
    with pytest.raises(InvalidParameterError, match="circle, line, figure8"):
        make_path("spiral")
    with pytest.raises(InvalidParameterError, match="radius"):
        make_path("circle", radius=1.5)


def test_csv(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("# a comment\nt,x,z,sub0,b0\n0,0,0,0,0\n1,1,-1,0.5,1\n2,0,0,0,0\n")
    path = read_csv_path(f, mode="velocity")
    s = path(0.5)
    np.testing.assert_allclose(s.axes, [0.5, 0.0, -0.5])  # y filled with 0 so z keeps index 2
    np.testing.assert_allclose(s.sub, [0.25])
    assert s.buttons == (False,) and path(1.2).buttons == (True,)
    assert s.mode == "velocity" and path.duration == 2.0
    assert not path.finished(2.0) and path.finished(2.1)
    assert make_path(str(f)).duration == 2.0


def test_csv_with_a_byte_order_mark_is_read(tmp_path):
    """Spreadsheets write a UTF-8 BOM before the header: the same reader as ik --targets drops it."""
    f = tmp_path / "bom.csv"
    f.write_bytes("\ufefft,x\n0,0\n1,0.5\n".encode())
    path = read_csv_path(f)
    np.testing.assert_allclose(path(1.0).axes[:1], [0.5])


@pytest.mark.parametrize(
    "text,match",
    [
        ("x,y\n0,0\n1,0\n", "bad.csv:1: no 't' column"),
        ("t,x\n0,0\n1\n", r":3: 1 values"),
        ("t,x\n0,0\n1,abc\n", r":3: column 'x': 'abc' is not a number"),
        ("t,x\n0,0\n0,1\n", r":3: column 't': 0 is not after 0; values must increase"),
        ("t,q\n0,0\n", "unknown column 'q'"),
        ("t,x\n0,0\n1,2\n", r"bad.csv:3: column 'x': 2 is outside \[-1, 1\]"),
        ("t,x\n", r"bad.csv: 0 data rows after the header; the scripted input needs at least 2 rows"),
        ("t,x\n0,0.5\n", r"bad.csv: 1 data row after the header"),
        ("\ufefft,x\n0,0\n1,\ufeff0.5\n", r":3: column 'x': '\ufeff0.5' is not a number"),
        ("t,x,b0\n0,0,0\n1,0,2\n", r":3: column 'b0': 2 is outside \[0, 1\]"),
    ],
)
def test_csv_errors_name_line_and_column(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(ScriptFileError, match=match):
        read_csv_path(f)


@pytest.mark.parametrize("name", ["knuckle", "scara", "youbot"])
@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_full_circle_is_followed_offline(name, mode):
    """The whole circle, simulated in controller time (no sockets), with dls.

    Tolerance: 5 % of the circle's diameter, after the first 0.5 s (the start transient).
    """
    robot = dhkit.load_robot(name)
    mapping = Mapping.for_robot(robot)
    radius = 0.05 if name == "knuckle" else 0.1  # the crane's 4 m circle stays clear of its telescope's stop
    period = suggested_period(radius, mapping.k_p, mapping.k_v, mode)
    path = make_path("circle", mode=mode, radius=radius, period=period)
    start = mapping.position(path.point(0.0)) if mode == "position" else mapping.x_w
    q0 = make_solver("dls", robot).position(start, q_seed=dexterous_configuration(robot)).q
    c = Controller(robot, "dls", mapping, mode=mode)
    act = SimulatedActuators(robot, q0=q0)
    dt, x0 = 0.02, act.tool_position()
    errors = []
    for k in range(int(period / dt)):
        act.step(c.step(path(k * dt), act.theta, dt), dt)
        errors.append(np.linalg.norm(act.tool_position() - path.tool_path((k + 1) * dt, mapping, x0)[0]))
    diameter = np.ptp(path.tool_path(np.linspace(0, period, 50), mapping, x0), axis=0).max()
    assert max(errors[25:]) < 0.05 * diameter, (max(errors), diameter)
