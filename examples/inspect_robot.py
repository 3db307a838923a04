"""Load a robot from a D-H file, run its forward kinematics three ways, and export a URDF."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import dhkit

ARM = """<robot name="planar2">
  <source>example</source>
  <kinematics convention="standard" angle="deg" length="m">
    <joint name="shoulder" type="revolute" theta="0" d="0.3" a="0.5" alpha="0" min="-120" max="120" velocity="90"/>
    <joint name="elbow" type="revolute" theta="0" d="0" a="0.4" alpha="0" min="-150" max="150" velocity="90"/>
  </kinematics>
</robot>
"""


def main(name: str | None = None) -> None:
    if name is None:  # no argument: write a small robot file of our own and load it by path
        path = Path(tempfile.mkdtemp()) / "planar2.xml"
        path.write_text(ARM)
        name = str(path)
    robot = dhkit.load_robot(name)
    q = robot.lower + 0.6 * (robot.upper - robot.lower)  # SI: rad and m, inside the limits
    ws = robot.workspace
    print(f"{robot.name}: {robot.n} joints, {robot.convention} D-H, box {ws.lower} .. {ws.upper} m")
    print("Pinocchio FK :", robot.fk(q)[:3, 3])
    print("numpy batch  :", robot.fk_batch(q[None])[0])
    print("Jacobian     :\n", robot.jacobian(q)[:3].round(4))
    urdf = Path(tempfile.mkdtemp()) / f"{robot.name}.urdf"
    urdf.write_text(robot.to_urdf())
    print("URDF written :", urdf)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
