"""Test helpers for the control guards: a planar two-link arm, a three-joint arm with keep-out zones, and busy
processes loading the CPU."""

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


THREE_JOINT = """<?xml version="1.0"?>
<robot name="arm2">
  <kinematics convention="standard" angle="deg" length="m">
    <joint name="j1" type="revolute" theta="0" d="0.4" a="0" alpha="90" min="-180" max="180" velocity="90"/>
    <joint name="j2" type="revolute" theta="0" d="0" a="0.5" alpha="0" min="-180" max="180" velocity="90"/>
    <joint name="j3" type="revolute" theta="0" d="0" a="0.5" alpha="0" min="-180" max="180" velocity="90"/>
  </kinematics>
  {zones}
</robot>
"""
WALL = '<keepout name="wall" type="box" xyz="0.8 0 0.4" size="0.1 2 2"/>'


def three_joint(zones: str = WALL):
    """A slew and two 0.5 m links (90 deg/s each) with ``zones`` (keep-out elements; default a wall at x 0.8 m)."""
    return robot_from_string(THREE_JOINT.format(zones=zones))


@contextmanager
def busy_processes(count: int = 2):
    """``count`` busy processes (one per core: a laptop compiling something) for the ``with`` block.

    Each spins until its stdin (a pipe from this process) closes: when the block ends, or when the test
    process dies. No time limit: on a loaded machine a module's load tests may take minutes, and a load
    that ended by the clock before them made them fail (``assert all(p.poll() is None ...)``)."""
    code = ("import os, sys, threading\n"
            "threading.Thread(target=lambda: (sys.stdin.read(), os._exit(0)), daemon=True).start()\n"
            "while True:\n    pass\n")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE) for _ in range(count)]
    try:
        yield procs
    finally:
        for p in procs:
            p.stdin.close()
            p.kill()
        for p in procs:
            p.wait(timeout=10)
