"""The one factory from a D-H chain to a Pinocchio model."""

from __future__ import annotations

import numpy as np

from dhkit.errors import MissingDependencyError


def build_model(robot):
    """A fixed-base Pinocchio ``Model`` of ``robot``'s arm.

    Joint ``i`` (``RZ`` or ``PZ``, named as in the file) is placed at ``C_{i-1}`` in its parent's
    moving frame; operational frames ``dh_0`` (the base frame), ``dh_1`` … ``dh_n`` (the D-H frames)
    and ``tool`` (the tool point) are added. Position and velocity limits come from the file.
    """
    try:
        import pinocchio as pin
    except ImportError as exc:  # pragma: no cover - pin is a core dependency
        raise MissingDependencyError("Pinocchio is missing: pip install 'pin==3.8.0'") from exc

    model = pin.Model()
    model.name = robot.name
    parent = 0
    for i, joint in enumerate(robot.joints):
        jmodel = pin.JointModelRZ() if joint.revolute else pin.JointModelPZ()
        parent = model.addJoint(parent, jmodel, pin.SE3(robot.consts[i]), joint.name,
                                np.array([1e9]), np.array([joint.velocity]),
                                np.array([joint.lower]), np.array([joint.upper]))
        # A massless body would make the model singular for dynamics users; a tiny one is harmless.
        model.appendBodyToJoint(parent, pin.Inertia.FromSphere(1e-3, 1e-3), pin.SE3.Identity())
    op = pin.FrameType.OP_FRAME
    model.addFrame(pin.Frame("dh_0", 0, 0, pin.SE3(robot.base), op))
    for i in range(robot.n):
        model.addFrame(pin.Frame(f"dh_{i + 1}", i + 1, 0, pin.SE3(robot.frame_after[i]), op))
    model.addFrame(pin.Frame("tool", robot.n, 0, pin.SE3(robot.consts[robot.n]), op))
    return model
