"""The mapping file's units and scales, and the link's rules for what counts as a PLC fault (no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dhkit import load_robot
from dhkit.plc.link import PlcLink
from dhkit.plc.mapping import PlcMapError, load_map

pytest.importorskip("asyncua")


@pytest.fixture(scope="module")
def crane():
    return load_robot("knuckle")


@pytest.fixture(scope="module")
def sea_map_text(crane):
    from dhkit.plc.sim import PlcSimulator
    from dhkit.sea.spectrum import SeaState, wave_components
    from dhkit.sea.vessel import VesselMotion
    from dhkit.sim.plant import MujocoPlant

    plant = MujocoPlant(crane, vessel=VesselMotion(wave_components(SeaState(2.5, 9.0), seed=1)))
    return PlcSimulator(crane, plant, "opc.tcp://127.0.0.1:4840").map_text()


def _link(plc_map, crane) -> PlcLink:
    return PlcLink(None, {}, plc_map, crane, publish_period=0.02)


def test_the_simulators_map_at_sea_converts_deg_and_mm_to_si(tmp_path, crane, sea_map_text):
    path = tmp_path / "plc.toml"
    path.write_text(sea_map_text)
    m = load_map(path, crane)
    fields = {f for f, _, _ in m.fields()}
    assert {"vessel[2]", "vessel.velocity[5]", "swing[1]", "swing.rate[0]", "rope_length[0]"} <= fields
    link = _link(m, crane)
    for j, value in zip(m.joints, (90.0, 30.0, -60.0, 6500.0, 12000.0)):  # deg, deg, deg, mm, mm
        link._on_value(f"joints.{j.name}.actual", value, None)
    assert np.allclose(link.theta, [math.pi / 2, math.radians(30), math.radians(-60), 6.5])
    assert np.allclose(link.theta_sub, [12.0])
    for i, value in enumerate((100.0, -200.0, 1500.0, 2.0, -1.0, 0.5)):  # mm and deg
        assert link.vector("vessel") is None  # not before all six are known
        link._on_value(f"vessel[{i}]", value, None)
    assert np.allclose(link.vector("vessel"), [0.1, -0.2, 1.5, math.radians(2), math.radians(-1), math.radians(0.5)])
    link._on_value("rope_length[0]", 12000.0, None)
    assert np.allclose(link.vector("rope_length"), [12.0])
    # and back: a setpoint of 0.1 rad is 5.73 deg on the PLC, the winch's 12 m is 12000 mm
    assert math.isclose(m.joints[0].scale.to_plc(0.1), math.degrees(0.1))
    assert math.isclose(m.joints[-1].scale.to_plc(12.0), 12000.0)


def test_a_scale_multiplies_the_unit(tmp_path, crane, sea_map_text):
    path = tmp_path / "plc.toml"
    path.write_text(sea_map_text.replace('unit = "mm"', 'unit = "mm"\nscale = 10', 1))  # the telescope in 0.1 mm
    m = load_map(path, crane)
    telescope = next(j for j in m.joints if j.name == "telescope")
    assert math.isclose(telescope.scale.to_plc(6.5), 65000.0) and math.isclose(telescope.scale.from_plc(65000.0), 6.5)
    path.write_text(sea_map_text.replace('unit = "mm"', 'unit = "mm"\nscale = 0', 1))
    with pytest.raises(PlcMapError, match="joints.telescope.scale: must be a finite number other than 0"):
        load_map(path, crane)


def test_what_makes_the_plc_untrustworthy(tmp_path, crane, sea_map_text):
    from asyncua import ua

    path = tmp_path / "plc.toml"
    path.write_text(sea_map_text)
    m = load_map(path, crane)
    link = _link(m, crane)
    assert "no value" in link.fault()  # nothing read yet: the bridge does not report a position it never saw
    for j in m.joints:
        link._on_value(f"joints.{j.name}.actual", 1.0 if j.name != "telescope" else 100.0, None)
    link._on_value("plc.heartbeat", 1, None)
    now = link.beat_at
    assert link.fault(now) is None
    assert "has not changed for" in link.fault(now + m.heartbeat_timeout + 0.01)  # the PLC's dead man
    link._on_value("plc.heartbeat", 2, None)
    assert link.fault() is None
    link._on_value("joints.slew.actual", 3.0, ua.StatusCode(ua.StatusCodes.BadSensorFailure))
    assert "BadSensorFailure" in link.fault()
    assert np.isclose(link.theta[0], math.radians(1.0))  # the last good value is kept, not the bad one
    link._on_value("joints.slew.actual", 3.0, None)
    assert link.fault() is None
    link._on_value("plc.fault", True, None)
    assert "reports a fault" in link.fault()
    link._on_value("plc.fault", False, None)
    link._on_value("joints.knuckle.actual", float("nan"), None)
    assert "not finite" in link.fault()
