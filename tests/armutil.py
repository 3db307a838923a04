"""Test helpers for the control guards: a planar two-link arm, and busy processes loading the CPU."""

from __future__ import annotations

import subprocess
import sys
from contextlib import contextmanager

from dhkit.model.robot import robot_from_string

TWO_LINK = """<?xml version="1.0"?>
<robot name="twolink" format="1">
  <kinematics convention="standard" angle="deg" length="m">
    <joint name="shoulder" type="revolute" theta="0" d="0" a="1" alpha="0" min="{lo}" max="{hi}" velocity="90"/>
    <joint name="elbow" type="revolute" theta="0" d="0" a="1" alpha="0" min="-170" max="170" velocity="90"/>
  </kinematics>
</robot>
"""


def two_link(shoulder: tuple[float, float] = (0.0, 90.0)):
    """Two links of 1 m in the plane, 90 deg/s each; ``shoulder`` its limits [deg], the elbow +-170 deg."""
    return robot_from_string(TWO_LINK.format(lo=shoulder[0], hi=shoulder[1]))


@contextmanager
def busy_processes(seconds: float, count: int = 2):
    """``count`` busy processes (one per core: a laptop compiling something) for the ``with`` block.

    Each ends by itself after ``seconds`` even if the test process dies; leaving the block kills them."""
    code = f"import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end:\n    pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(count)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=10)
