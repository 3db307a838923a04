"""The :class:`Robot`: a D-H table with limits, and everything derived from it.

One source of truth: the Pinocchio model, the vectorised numpy FK, the URDF, the viewer geometry and
the workspace are all built from the same factorised chain (see :mod:`dhkit.model.dh`)::

    world_T_tool(q) = C_0 · J_1(q_1) · C_1 · J_2(q_2) ··· J_n(q_n) · C_n

``C_0`` holds the base placement, ``C_n`` the tool transform. All values are SI (m, rad).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from dhkit.errors import DHKitWarning, InvalidConfigurationError, RobotNotFoundError
from dhkit.model.dh import DHJoint, chain_constants
from dhkit.model.geometry import KeepOut, LinkGeometry, LinkPlan
from dhkit.model.pinocchio_model import build_model
from dhkit.model.robotfile import RobotSpec, SubChainSpec, parse_robot, read_robot_file
from dhkit.model.urdf import robot_to_urdf
from dhkit.model.workspace import Workspace, compute_workspace


def _check_q(q, n: int, what: str = "q") -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.shape != (n,):
        raise InvalidConfigurationError(f"{what} has shape {arr.shape}; expected ({n},)")
    if not np.isfinite(arr).all():
        raise InvalidConfigurationError(f"{what} has a non-finite value: {arr.tolist()}")
    return arr


DEFAULT_ACCELERATION_RAMP = 2.0  # [s] at sea, a joint without an acceleration limit reaches full speed in this
#                                  time (the ramp of hydraulic offshore crane drives, 2-3 s; see docs/robot-format.md)


class Chain:
    """A serial D-H chain: numpy FK (single and batched) and position Jacobians."""

    def __init__(self, joints: tuple[DHJoint, ...], convention: str, base: np.ndarray, tool: np.ndarray):
        self.joints = joints
        self.convention = convention
        self.base = np.array(base, dtype=float)
        self.tool = np.array(tool, dtype=float)
        self.n = len(joints)
        self.consts, self.frame_after = chain_constants(joints, convention, self.base, self.tool)
        self.revolute = np.array([j.revolute for j in joints])
        self.lower = np.array([j.lower for j in joints])
        self.upper = np.array([j.upper for j in joints])
        self.velocity_limit = np.array([j.velocity for j in joints])
        # [rad/s^2 or m/s^2]; inf where the file gives no acceleration limit
        self.acceleration_limit = np.array([np.inf if j.acceleration is None else j.acceleration for j in joints])
        # [rad/s^3 or m/s^3]; inf where the file gives no jerk limit (then every joint has none)
        self.jerk_limit = np.array([np.inf if j.jerk is None else j.jerk for j in joints])
        for arr in (self.consts, self.frame_after, self.revolute, self.lower, self.upper, self.velocity_limit,
                    self.acceleration_limit, self.jerk_limit):
            arr.setflags(write=False)

    @property
    def jerk_limited(self) -> bool:
        """Whether the file gives this chain's joints jerk limits (all of them or none, the file says)."""
        return bool(np.isfinite(self.jerk_limit).any())

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def _default_accelerations(self, ramp: float) -> tuple[str, ...]:
        """Joints without an acceleration limit get ``velocity / ramp``; their names."""
        missing = ~np.isfinite(self.acceleration_limit)
        self.acceleration_limit = np.where(missing, self.velocity_limit / ramp, self.acceleration_limit)
        self.acceleration_limit.setflags(write=False)
        return tuple(n for n, m in zip(self.joint_names, missing) if m)

    @property
    def home(self) -> np.ndarray:
        """Where the chain rests at start-up ``(n,)``: each joint's ``home`` from the file where it gives
        one, else :meth:`_neutral`."""
        given = np.array([np.nan if j.home is None else j.home for j in self.joints])
        return np.where(np.isnan(given), self._neutral(), given)

    def _neutral(self) -> np.ndarray:
        """The rest of a joint without ``home``: zero where the limits allow it, else the mid-range."""
        return np.where((self.lower <= 0) & (self.upper >= 0), 0.0, 0.5 * (self.lower + self.upper))

    @cached_property
    def link_plan(self) -> LinkPlan:
        """The chain's D-H stick figure (:class:`~dhkit.model.geometry.LinkPlan`): the segments the viewer
        draws and the keep-out capsules follow."""
        return LinkPlan.of(self)

    @cached_property
    def _link_terms(self) -> np.ndarray:
        """``(n, 3, 16)``: ``J_i(q) C_i = u·M0 + v·M1 + M2`` with ``(u, v) = (cos q, sin q)`` or ``(q, 0)``.

        A z rotation is ``cos q·diag(1,1,0,0) + sin q·[[0,-1],[1,0]] + diag(0,0,1,1)``, a z slide is
        ``I + q·E_23``: either way affine in two numbers, so a whole batch of link transforms is one
        small matrix product (this is what makes the batch FK cheap enough for a GA population).
        """
        rot_c, rot_s, rot_1 = np.diag([1.0, 1, 0, 0]), np.zeros((4, 4)), np.diag([0.0, 0, 1, 1])
        rot_s[0, 1], rot_s[1, 0] = -1.0, 1.0
        slide = np.zeros((4, 4))
        slide[2, 3] = 1.0
        terms = np.zeros((self.n, 3, 16))
        for i in range(self.n):
            c = self.consts[i + 1]
            if self.revolute[i]:
                terms[i] = [(rot_c @ c).ravel(), (rot_s @ c).ravel(), (rot_1 @ c).ravel()]
            else:
                terms[i] = [(slide @ c).ravel(), np.zeros(16), c.ravel()]
        terms.setflags(write=False)
        return terms

    def _link_transforms(self, qs: np.ndarray) -> np.ndarray:
        """``(N, n, 4, 4)``: ``K_i = J_i(q_i) C_i`` for a batch, so that ``world_T_tool = C_0 K_1 ... K_n``."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        v = np.empty(qs.shape + (1, 3))
        v[..., 0, 0] = np.where(self.revolute, np.cos(qs), qs)
        v[..., 0, 1] = np.where(self.revolute, np.sin(qs), 0.0)
        v[..., 0, 2] = 1.0
        return (v @ self._link_terms).reshape(qs.shape[0], self.n, 4, 4)

    def fk_batch_transforms(self, qs: np.ndarray) -> np.ndarray:
        """Tool placements ``(N, 4, 4)`` for joint vectors ``(N, n)``."""
        k = self._link_transforms(qs)
        t = self.consts[0] @ k[:, 0]
        for i in range(1, self.n):
            t = t @ k[:, i]
        return t

    def _apply_joint(self, t: np.ndarray, q: np.ndarray, i: int) -> np.ndarray:
        """``t · J_i(q)`` without building J: a z rotation mixes columns 0 and 1, a slide moves column 3."""
        out = np.array(t, dtype=float, copy=True)
        if self.revolute[i]:
            c, s = np.cos(q)[:, None], np.sin(q)[:, None]
            x, y = t[..., :3, 0], t[..., :3, 1]
            out[..., :3, 0] = c * x + s * y
            out[..., :3, 1] = c * y - s * x
        else:
            out[..., :3, 3] = t[..., :3, 3] + t[..., :3, 2] * q[:, None]
        return out

    def fk_batch(self, qs: np.ndarray) -> np.ndarray:
        """Tool positions ``(N, 3)`` [m] for joint vectors ``(N, n)``."""
        return self.fk_batch_transforms(qs)[:, :3, 3]

    def joint_frames_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(frames, tool)``: joint i's moving frame ``(N, n, 4, 4)`` and the tool ``(N, 4, 4)``."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        n_cfg = qs.shape[0]
        frames = np.empty((n_cfg, self.n, 4, 4))
        t = np.broadcast_to(self.consts[0], (n_cfg, 4, 4))
        for i in range(self.n):
            t = self._apply_joint(t, qs[:, i], i)
            frames[:, i] = t
            t = t @ self.consts[i + 1]
        return frames, t

    def position_jacobian_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p, J)``: tool positions ``(N, 3)`` and world-frame position Jacobians ``(N, 3, n)``.

        Joint i turns about (slides along) the z axis of ``C_0 K_1 ... K_{i-1}``, through its origin.
        """
        k = self._link_transforms(qs)
        n_cfg = k.shape[0]
        z = np.empty((n_cfg, self.n, 3))
        o = np.empty((n_cfg, self.n, 3))
        t = np.broadcast_to(self.consts[0], (n_cfg, 4, 4))
        for i in range(self.n):
            z[:, i], o[:, i] = t[:, :3, 2], t[:, :3, 3]
            t = t @ k[:, i]
        p = t[:, :3, 3]
        jac = np.where(self.revolute[None, :, None], np.cross(z, p[:, None, :] - o), z)
        return p, np.transpose(jac, (0, 2, 1))

    def dh_frames(self, q: np.ndarray) -> np.ndarray:
        """The D-H frames ``(n + 2, 4, 4)`` in the world: frame 0 (base), frames 1..n, then the tool."""
        frames, tool = self.joint_frames_batch(np.asarray(q, dtype=float)[None, :])
        out = np.empty((self.n + 2, 4, 4))
        out[0] = self.base
        out[1:-1] = frames[0] @ self.frame_after
        out[-1] = tool[0]
        return out


@dataclass(frozen=True)
class SubChainPose:
    """The end-effector sub-chain's frames ``(m + 2, 4, 4)`` (attachment, D-H frames, tool) in the world."""

    frames: np.ndarray

    @property
    def tool_position(self) -> np.ndarray:
        return self.frames[-1, :3, 3]


class SubChain(Chain):
    """An end-effector sub-chain (crane winch, gripper) commanded separately from the arm."""

    def __init__(self, spec: SubChainSpec, convention: str):
        super().__init__(spec.joints, convention, spec.base, spec.tool)
        self.name, self.attach, self.orientation = spec.name, spec.attach, spec.orientation

    def _neutral(self) -> np.ndarray:
        """A sub-chain joint without ``home`` rests mid-range (a rope half paid out, a gripper half open)."""
        return 0.5 * (self.lower + self.upper)

    def attachment(self, robot: Robot, q_arm: np.ndarray) -> np.ndarray:
        """World placement ``(4, 4)`` the sub-chain hangs from, for arm joints ``q_arm``."""
        return self.attachment_batch(robot, np.asarray(q_arm, dtype=float)[None])[0]

    def attachment_batch(self, robot: Robot, qs: np.ndarray) -> np.ndarray:
        """World placements ``(N, 4, 4)`` the sub-chain hangs from, for arm joints ``qs (N, n)``."""
        frames, tool = robot.joint_frames_batch(qs)
        if self.attach == "tool":
            place = tool.copy()
        else:
            i = robot.joint_names.index(self.attach)
            place = frames[:, i] @ robot.frame_after[i]
        if self.orientation == "world":  # hangs with gravity: keep the point, drop the rotation
            place[:, :3, :3] = robot.base[:3, :3]
        return place

    def pose(self, robot: Robot, q_arm, q_sub) -> SubChainPose:
        q_sub = _check_q(q_sub, self.n, "q_sub")
        attach = self.attachment(robot, _check_q(q_arm, robot.n))
        frames = attach @ self.dh_frames(q_sub)
        return SubChainPose(np.concatenate([attach[None], frames]))


class Robot(Chain):
    """A manipulator from a D-H file: FK, Jacobian, limits, Pinocchio model, URDF and workspace."""

    def __init__(self, spec: RobotSpec):
        super().__init__(spec.joints, spec.convention, spec.base, spec.tool)
        self.spec = spec
        self.name = spec.name
        self.description = spec.description
        self.source = spec.source
        self.path = spec.path
        self.end_effector = SubChain(spec.end_effector, spec.convention) if spec.end_effector else None
        self.mount = spec.mount  # MountSpec (base on a vessel) or None (fixed ground)
        # At sea every joint needs an acceleration limit (the plant's servos, the compensation's shaping and
        # the keep-out braking all plan with it): a mounted robot's joints without one get velocity / ramp.
        self.default_accelerations: tuple[str, ...] = ()
        if self.mount is not None:
            chains = (self,) if self.end_effector is None else (self, self.end_effector)
            self.default_accelerations = sum((c._default_accelerations(DEFAULT_ACCELERATION_RAMP) for c in chains), ())
            if self.default_accelerations:
                ramp = f"{DEFAULT_ACCELERATION_RAMP:g} s"
                warnings.warn(f"{self.path or self.name}: no acceleration limit on "
                              f"{', '.join(self.default_accelerations)}: at sea they ramp to full speed in {ramp} "
                              f"(acceleration = velocity / {ramp}; docs/robot-format.md)", DHKitWarning, stacklevel=2)
        self.angle_scale = 1.0 if spec.angle_unit == "rad" else np.pi / 180.0
        self.length_scale = 1.0 if spec.length_unit == "m" else 1e-3

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {self.n} joints, {self.convention} D-H)"

    # ---- limits and units -------------------------------------------------------------------
    def check_q(self, q) -> np.ndarray:
        """``q`` as a float array of shape ``(n,)``, or :class:`InvalidConfigurationError`."""
        return _check_q(q, self.n)

    def clamp(self, q) -> np.ndarray:
        # = np.clip, without its Python-level wrapper (a few µs per call on the solvers' path)
        return np.minimum(np.maximum(np.asarray(q, dtype=float), self.lower), self.upper)

    def within_limits(self, q, tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def file_scale(self, chain: Chain | None = None) -> np.ndarray:
        """Per-joint factor from the file's units to SI (deg→rad, mm→m)."""
        chain = chain or self
        return np.where(chain.revolute, self.angle_scale, self.length_scale)

    def from_file_units(self, q) -> np.ndarray:
        return np.asarray(q, dtype=float) * self.file_scale()

    def to_file_units(self, q) -> np.ndarray:
        return np.asarray(q, dtype=float) / self.file_scale()

    # ---- kinematics via Pinocchio -----------------------------------------------------------
    @cached_property
    def _pin(self):
        model = build_model(self)
        return model, model.createData(), model.getFrameId("tool")

    def to_pinocchio(self):
        """The Pinocchio ``Model`` (one RZ/PZ joint per D-H row, a frame per D-H frame and ``tool``)."""
        return self._pin[0]

    def fk(self, q) -> np.ndarray:
        """World placement of the tool point ``(4, 4)``, computed by Pinocchio."""
        import pinocchio as pin

        model, data, tool = self._pin
        pin.forwardKinematics(model, data, self.check_q(q))
        return pin.updateFramePlacement(model, data, tool).homogeneous

    def position(self, q) -> np.ndarray:
        """Tool position ``(3,)`` [m] (Pinocchio)."""
        return self.fk(q)[:3, 3]

    def jacobian(self, q) -> np.ndarray:
        """Tool Jacobian ``(6, n)``: rows (v, omega) in world-aligned axes at the tool point."""
        import pinocchio as pin

        model, data, tool = self._pin
        return pin.computeFrameJacobian(model, data, self.check_q(q), tool, pin.LOCAL_WORLD_ALIGNED)

    # ---- keep-out zones (dhkit.model.geometry) --------------------------------------------------
    @cached_property
    def keepout(self) -> KeepOut:
        """The file's ``<keepout>`` zones and the checks against the robot's capsules (a
        :class:`~dhkit.model.geometry.KeepOut`, falsy when the file has none)."""
        return KeepOut(self, tuple(getattr(self.spec, "keepout", ())))

    @property
    def link_geometry(self) -> LinkGeometry:
        """The capsules (segments of the D-H stick figure, one radius each) the zones are checked against
        and the viewer draws (:class:`~dhkit.model.geometry.LinkGeometry`)."""
        return self.keepout.geometry

    # ---- derived artefacts --------------------------------------------------------------------
    def to_urdf(self) -> str:
        """A URDF of the arm (fixed base) that Pinocchio and Placo load with the same FK."""
        return robot_to_urdf(self)

    @cached_property
    def workspace(self) -> Workspace:
        """The tool's reachable bounding box and the GA's normalisation (seeded, cached)."""
        return compute_workspace(self)

    @cached_property
    def reach(self) -> float:
        """Largest distance from the base origin to a reachable tool point [m]."""
        ws = self.workspace
        return float(ws.reach)


def shipped_robots() -> list[str]:
    """Names of the robots that ship with dhkit."""
    folder = resources.files("dhkit.robots")
    return sorted(p.name[:-4] for p in folder.iterdir() if p.name.endswith(".xml"))


def load_robot(name_or_path: str | Path) -> Robot:
    """A shipped robot by name (``"knuckle"``, ``"knuckle.xml"``) or a robot file by path."""
    path = Path(name_or_path)
    if path.is_file():
        return Robot(read_robot_file(path))
    stem = path.name[:-4] if path.name.endswith(".xml") else path.name
    if path.parent == Path(".") and stem in shipped_robots():
        ref = resources.files("dhkit.robots") / f"{stem}.xml"
        return Robot(parse_robot(ref.read_bytes(), f"robots/{stem}.xml"))
    raise RobotNotFoundError(f"'{name_or_path}' is neither a robot file nor a shipped robot; "
                             f"shipped: {', '.join(shipped_robots())}")


def robot_from_string(xml: str, path: str = "<string>") -> Robot:
    """A robot from robot-file content (tests, generated files)."""
    return Robot(parse_robot(xml, path))
