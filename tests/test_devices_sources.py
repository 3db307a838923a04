"""The scripted demo source of dhkit run and dhkit input (dhkit.devices.sources)."""

from __future__ import annotations

import numpy as np
import pytest

from dhkit.control.mapping import Mapping
from dhkit.devices.script import default_period
from dhkit.devices.sources import scripted_source
from dhkit.jsonable import jsonable
from dhkit.net.robot_wire import robot_info


def _welcome(robot):
    return {"mapping": Mapping.for_robot(robot).to_json(), "robot": jsonable(robot_info(robot))}


def test_the_demo_swings_the_hook_and_input_does_not(knuckle):
    welcome = _welcome(knuckle)
    m = welcome["mapping"]
    demo = scripted_source(welcome, path="circle", mode="position", radius=0.1, period=None, duration=None)
    assert demo.period == pytest.approx(default_period(0.1, m["k_p"], m["k_v"], "position", "circle"))
    assert demo.description.startswith("the scripted circle (position mode, radius 0.1, period ")
    assert demo.description.endswith(" s, hook swinging)")
    swings = {float(demo(t).sub[0]) for t in np.linspace(0.0, demo.period, 7)}
    assert len(swings) > 3 and all(-1.0 <= s <= 1.0 for s in swings)
    plain = scripted_source(welcome, path="circle", mode="velocity", radius=0.1, period=12.0, duration=None,
                            swing_hook=False)
    assert plain.period == 12.0 and plain(1.0).sub is None and plain.description.endswith("period 12.0 s)")


def test_a_robot_without_a_sub_chain(youbot):
    demo = scripted_source(_welcome(youbot), path="line", mode="position", radius=0.2, period=9.0, duration=5.0)
    assert demo(1.0).sub is None and demo.description.endswith("period 9.0 s)") and demo.finished(6.0)
