"""``dhkit robots``, ``show``, ``fk``, ``urdf``: inspect robots from D-H files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from dhkit_cli.common import console, errors_to_exit, fmt, load, make_parent, print_json

RobotArg = Annotated[
    str, typer.Argument(help="A shipped robot name (`dhkit robots` lists them) or a path to a robot XML file.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON (SI units: m, rad) for scripts.")]


def _unit(robot, joint) -> str:
    return robot.spec.angle_unit if joint.revolute else robot.spec.length_unit


def _joint_rows(robot, chain):
    """D-H rows in the file's units: (name, type, theta, d, a, alpha, min, max, velocity)."""
    ang, length = 1.0 / robot.angle_scale, 1.0 / robot.length_scale
    for j in chain.joints:
        var = ang if j.revolute else length
        yield j, (j.theta * ang, j.d * length, j.a * length, j.alpha * ang, j.lower * var, j.upper * var,
                  j.velocity * var)


def _short(text: str, width: int = 48) -> str:
    return text if len(text) <= width else text[: width - 1].rsplit(" ", 1)[0] + " …"


def show_json(robot) -> dict:
    def joints(chain):
        return [{"name": j.name, "type": j.type, "theta": j.theta, "d": j.d, "a": j.a, "alpha": j.alpha,
                 "lower": j.lower, "upper": j.upper, "velocity": j.velocity} for j in chain.joints]

    out = {"name": robot.name, "description": robot.description, "source": robot.source,
           "convention": robot.convention,
           "units": {"angle": robot.spec.angle_unit, "length": robot.spec.length_unit},
           "joints": joints(robot), "base": robot.base, "tool": robot.tool,
           "workspace": {"lower": robot.workspace.lower, "upper": robot.workspace.upper,
                         "reach": robot.workspace.reach}}
    ee = robot.end_effector
    out["end_effector"] = None if ee is None else {
        "name": ee.name, "attach": ee.attach, "orientation": ee.orientation, "joints": joints(ee),
        "base": ee.base, "tool": ee.tool}
    out["keepout"] = [{**z.describe(), "line": z.line} for z in robot.keepout.zones]
    return out


def _zone_shape(zone, lu: str, scale: float) -> str:
    """A zone's size in the file's length unit: box sizes, cylinder radius and length, half-space normal."""
    if zone.type == "box":
        return "size " + " x ".join(f"{v / scale:g}" for v in zone.size) + f" {lu}"
    if zone.type == "cylinder":
        return f"radius {zone.radius / scale:g} {lu}, length {zone.length / scale:g} {lu}"
    return "normal " + fmt(zone.normal, 3) + " (out of the zone)"


def zone_table(robot) -> Table:
    """The robot file's keep-out zones (base frame, the file's length unit)."""
    lu, scale = robot.spec.length_unit, robot.length_scale
    table = Table(title="keep-out zones (<keepout>; centre in the base frame)", title_justify="left")
    for col in ("zone", "type", "frame", "applies", f"centre \\[{lu}]", "shape", "line"):
        table.add_column(col)
    for z in robot.keepout.zones:
        table.add_row(z.name, z.type, z.frame, z.applies, fmt(np.asarray(z.center) / scale, 3),
                      _zone_shape(z, lu, scale), str(z.line))
    return table


def zones_at(robot, q) -> dict:
    """Which zones the robot penetrates at arm joints ``q`` (SI): ``inside`` (the arm's links), ``hook``
    (zones the sub-chain enters with its joints at their home, beyond the arm's) and ``clearance`` per zone [m]."""
    keepout = robot.keepout
    if not keepout:
        return {"inside": [], "hook_inside": [], "clearance": {}}
    arm = list(keepout.hits(q))
    sub = robot.end_effector
    q_sub = None if sub is None else sub.home
    hook = [] if q_sub is None else [z for z in keepout.hits(q, q_sub) if z not in arm]
    return {"inside": arm, "hook_inside": hook, "clearance": keepout.clearances(q, q_sub)}


def register(app: typer.Typer) -> None:
    @app.command("robots")
    @errors_to_exit
    def robots_cmd(json_out: JsonOpt = False) -> None:
        """List the shipped robots: DOF, joint types, reach and where their numbers come from."""
        from dhkit import load_robot, shipped_robots

        rows = []
        for name in shipped_robots():
            r = load_robot(name)
            types = "".join("R" if j.revolute else "P" for j in r.joints)
            ee = r.end_effector
            sub = {"name": ee.name, "joints": list(ee.joint_names)} if ee else None
            rows.append({"name": name, "dof": r.n, "joints": types, "end_effector": sub,
                         "convention": r.convention, "reach": r.workspace.reach, "source": r.source})
        if json_out:
            print_json(rows)
            return
        table = Table(title="Shipped robots", title_justify="left")
        for col in ("name", "DOF", "joints", "end effector", "D-H", "reach \\[m]", "source"):
            table.add_column(col, overflow="fold", no_wrap=col != "source")
        for row in rows:
            ee = row["end_effector"]
            table.add_row(row["name"], str(row["dof"]), row["joints"],
                          f"{ee['name']} ({', '.join(ee['joints'])})" if ee else "-",
                          row["convention"], f"{row['reach']:.3f}", _short(row["source"]))
        console.print(table)

    @app.command("show")
    @errors_to_exit
    def show_cmd(robot: RobotArg, json_out: JsonOpt = False) -> None:
        """Show a robot's D-H table and limits, in the file's units."""
        r = load(robot)
        if json_out:
            print_json(show_json(r))
            return
        console.print(f"[bold]{r.name}[/]: {r.description}")
        console.print(f"[dim]source:[/] {r.source}", highlight=False)
        console.print(f"D-H convention: [bold]{r.convention}[/] "
                      + ("(T = Rz(θ) Tz(d) Tx(a) Rx(α))" if r.convention == "standard"
                         else "(Craig: T = Tx(a) Rx(α) Rz(θ) Tz(d))"))
        chains = [("arm", r)] + ([(f"end effector '{r.end_effector.name}' (attached to "
                                   f"{r.end_effector.attach}, orientation {r.end_effector.orientation})",
                                   r.end_effector)] if r.end_effector else [])
        au, lu = r.spec.angle_unit, r.spec.length_unit
        for title, chain in chains:
            table = Table(title=title, title_justify="left")
            for col in ("joint", "type", f"θ \\[{au}]", f"d \\[{lu}]", f"a \\[{lu}]", f"α \\[{au}]", "min", "max",
                        "velocity"):
                table.add_column(col, justify="right" if col not in ("joint", "type") else "left")
            for j, vals in _joint_rows(r, chain):
                u = _unit(r, j)
                table.add_row(j.name, j.type, *(f"{v:g}" for v in vals[:4]), f"{vals[4]:g} {u}",
                              f"{vals[5]:g} {u}", f"{vals[6]:g} {u}/s")
            console.print(table)
        if r.keepout:
            console.print(zone_table(r))
        ws = r.workspace
        console.print(f"workspace box \\[m]: {fmt(ws.lower, 3)} .. {fmt(ws.upper, 3)}, reach {ws.reach:.3f} m")

    @app.command("fk", context_settings={"ignore_unknown_options": True})
    @errors_to_exit
    def fk_cmd(robot: RobotArg,
               q: Annotated[list[float], typer.Argument(
                   help="Joint values in the robot file's units (deg or rad, m or mm); negative values work.")],
               json_out: JsonOpt = False) -> None:
        """Forward kinematics: the tool point's position and orientation for joint values Q."""
        from dhkit.errors import InvalidConfigurationError
        from dhkit.model.dh import matrix_rpy

        r = load(robot)
        if len(q) != r.n:
            raise InvalidConfigurationError(
                f"{r.name} has {r.n} joints ({', '.join(r.joint_names)}); got {len(q)} values")
        q_si = r.from_file_units(q)
        t = r.fk(q_si)
        outside = [j.name for j, v in zip(r.joints, q_si) if not j.lower - 1e-12 <= v <= j.upper + 1e-12]
        zones = zones_at(r, q_si)
        if json_out:
            print_json({"q": q_si, "position": t[:3, 3], "rotation": t[:3, :3], "rpy": matrix_rpy(t[:3, :3]),
                        "within_limits": not outside, "zones_hit": zones["inside"],
                        "hook_zones_hit": zones["hook_inside"], "zone_clearance": zones["clearance"]})
            return
        rpy = np.degrees(matrix_rpy(t[:3, :3]))
        console.print(f"tool position \\[m]: {fmt(t[:3, 3])}")
        console.print(f"tool roll-pitch-yaw \\[deg]: {fmt(rpy, 2)}")
        console.print("rotation:\n" + "\n".join("  " + fmt(row) for row in t[:3, :3]))
        if outside:
            console.print(f"[yellow]warning:[/] outside the joint limits: {', '.join(outside)}")
        if zones["inside"]:
            console.print(f"[red]inside keep-out zone[/] {', '.join(repr(z) for z in zones['inside'])}: "
                          "the controller never commands this configuration", highlight=False)
        if zones["hook_inside"]:
            console.print(f"[yellow]warning:[/] with the {r.end_effector.name} at its home "
                          f"({fmt(r.end_effector.home, 3)}, SI) the hook is inside "
                          f"keep-out zone {', '.join(repr(z) for z in zones['hook_inside'])}", highlight=False)
        if r.keepout and not zones["inside"] and not zones["hook_inside"]:
            near = min(zones["clearance"], key=zones["clearance"].get)
            console.print(f"clear of the keep-out zones (nearest: '{near}', "
                          f"{zones['clearance'][near]:.4g} m)", highlight=False)

    @app.command("urdf")
    @errors_to_exit
    def urdf_cmd(robot: RobotArg,
                 output: Annotated[Path | None, typer.Option(
                     "-o", "--output", help="Write to this file instead of stdout.")] = None) -> None:
        """Export the arm as a URDF (for ROS/RViz, Pinocchio, Placo, ...)."""
        r = load(robot)
        text = r.to_urdf()
        if output is None:
            typer.echo(text, nl=False)
        else:
            make_parent(output)
            output.write_text(text)
            console.print(f"wrote {output} ({len(text)} bytes)")


def register_tour(app: typer.Typer) -> None:
    @app.command("tour")
    @errors_to_exit
    def tour_cmd() -> None:
        """A quick tour: each shipped robot and its FK at a few poses (no server, no viewer)."""
        from dhkit import load_robot, shipped_robots

        for name in shipped_robots():
            r = load_robot(name)
            console.rule(f"[bold]{r.name}[/] — {r.n} joints, {r.convention} D-H")
            for label, q in (("home", r.home), ("quarter", r.lower + 0.25 * (r.upper - r.lower))):
                console.print(f"  {label:>9}: q \\[{r.spec.angle_unit}/{r.spec.length_unit}] = "
                              f"{fmt(r.to_file_units(q), 2)} → tool {fmt(r.position(q), 3)} m")
