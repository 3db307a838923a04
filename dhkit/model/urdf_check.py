"""The independent check of a URDF import: a D-H robot's FK against the URDF's own (Pinocchio's parser)."""

from __future__ import annotations

import math
from xml.parsers import expat

import numpy as np

from dhkit.errors import URDFImportError

CHECK_SAMPLES = 200


def _angle(delta: np.ndarray) -> float:
    """Rotation angle [rad] of a 3x3 rotation, accurate near 0 (atan2 of the skew part and the trace)."""
    skew = np.array([delta[2, 1] - delta[1, 2], delta[0, 2] - delta[2, 0], delta[1, 0] - delta[0, 1]])
    return float(np.arctan2(0.5 * np.linalg.norm(skew), 0.5 * (np.trace(delta) - 1)))


def _with_limits(text: str) -> str:
    """``text`` with a ``<limit>`` added to every revolute or prismatic joint that lacks one.

    The URDF specification requires it and Pinocchio's parser (urdfdom) refuses the whole file
    without it; the importer reads such a joint as continuous (a warning), so the check must too.
    """
    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    open_joints: list[list] = []  # [byte index after the start tag, type, has a limit]
    missing: list[int] = []
    raw = text.encode()

    def start(tag, attrs):
        if tag == "joint" and open_joints == [] and attrs.get("type") in ("revolute", "prismatic"):
            open_joints.append([raw.index(b">", parser.CurrentByteIndex) + 1, attrs["type"], False])
        elif tag == "limit" and open_joints:
            open_joints[-1][2] = True

    def end(tag):
        if tag == "joint" and open_joints:
            at, _kind, has_limit = open_joints.pop()
            if not has_limit:
                missing.append(at)

    parser.StartElementHandler, parser.EndElementHandler = start, end
    parser.Parse(raw, True)
    limit = b'<limit lower="-3.14159265358979" upper="3.14159265358979" effort="0" velocity="0"/>'
    for at in sorted(missing, reverse=True):
        raw = raw[:at] + limit + raw[at:]
    return raw.decode()


def pinocchio_model(urdf: bytes | str, path: str = "<urdf>"):
    """Pinocchio's model of a URDF; what its parser refuses becomes one :class:`URDFImportError` line."""
    import pinocchio as pin

    text = urdf.decode() if isinstance(urdf, bytes) else urdf
    try:
        return pin.buildModelFromXML(_with_limits(text))
    except (ValueError, RuntimeError) as exc:
        first = " ".join(str(exc).split("\n")[0].split()) or type(exc).__name__
        raise URDFImportError(f"Pinocchio's URDF parser (urdfdom) refuses the file: {first}", path=path) from None


def check_against_urdf(robot, urdf: bytes | str, base: str, tip: str, joint_names, samples: int = CHECK_SAMPLES,
                       seed: int = 0, path: str = "<urdf>") -> tuple[float, float]:
    """Largest ``(position [m], orientation [rad])`` deviation of ``robot``'s FK from the URDF's (Pinocchio).

    The URDF is loaded whole; joints outside the chain stay at zero, ``robot``'s joints are matched by
    name, ``base`` and ``tip`` are links (a joint of the same name, common in vendor files, is not
    taken for one). Samples are seeded uniform draws inside ``robot``'s limits.
    """
    import pinocchio as pin

    model = pinocchio_model(urdf, path)
    data = model.createData()
    fb, ft = (model.getFrameId(name, pin.FrameType.BODY) for name in (base, tip))
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(samples, robot.n))
    ours = robot.fk_batch_transforms(qs)
    pos_err = rot_err = 0.0
    ids = [model.getJointId(n) for n in joint_names]
    for q, mine in zip(qs, ours):
        qp = pin.neutral(model)
        for jid, v in zip(ids, q):
            jm = model.joints[jid]
            if jm.nq == 2:
                qp[jm.idx_q:jm.idx_q + 2] = (math.cos(v), math.sin(v))
            else:
                qp[jm.idx_q] = v
        pin.framesForwardKinematics(model, data, qp)
        ref = (data.oMf[fb].inverse() * data.oMf[ft]).homogeneous
        pos_err = max(pos_err, float(np.linalg.norm(ref[:3, 3] - mine[:3, 3])))
        rot_err = max(rot_err, _angle(ref[:3, :3].T @ mine[:3, :3]))
    return pos_err, rot_err
