"""The robot as a welcome describes it: its name, joints, limits and fingerprint, and its robot file."""

from __future__ import annotations

from dhkit.net.codec import MAX_LINE
from dhkit.net.protocol import robot_fingerprint

ROBOT_FILE_MAX = 3 * MAX_LINE  # [bytes] the largest robot file a welcome carries (a client reads 4 x MAX_LINE a line)


def robot_file(robot) -> dict | None:
    """``{"name": file name, "xml": text}``: the robot file the robot was parsed from, for the views' welcome
    (they build the robot from it), or None when there is none that gives this robot (built in code, changed
    after parsing: the text must reproduce the fingerprint) or it is larger than :data:`ROBOT_FILE_MAX`."""
    from dhkit.errors import DHKitError
    from dhkit.model.fingerprint import fingerprint
    from dhkit.model.robotfile import parse_robot

    spec = robot.spec
    text = getattr(spec, "text", None)
    if not text or len(text.encode("utf-8")) > ROBOT_FILE_MAX:
        return None
    try:
        if fingerprint(parse_robot(text, spec.path or "<welcome>")) != fingerprint(spec):
            return None
    except DHKitError:
        return None
    name = (spec.path or f"{robot.name}.xml").replace("\\", "/").rsplit("/", 1)[-1]
    return {"name": name, "xml": text}


def robot_info(robot) -> dict:
    sub = robot.end_effector
    return {
        "name": robot.name,
        "fingerprint": robot_fingerprint(robot),
        "n": robot.n,
        "joint_names": list(robot.joint_names),
        "lower": robot.lower,
        "upper": robot.upper,
        "velocity_limit": robot.velocity_limit,
        "home": robot.home,
        "sub": None
        if sub is None
        else {
            "name": sub.name,
            "m": sub.n,
            "joint_names": list(sub.joint_names),
            "lower": sub.lower,
            "upper": sub.upper,
            "velocity_limit": sub.velocity_limit,
            "home": sub.home,
        },
    }
