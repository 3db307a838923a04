"""The input vector and its scaling to the robot's workspace: the paper's equations (1) and (2).

The input vector ``s`` has no semantics of its own (the paper's Fig. 1); this module gives it a layout
and the Controller interprets it:

``axes`` ``(k,)`` in ``[-1, 1]``
    ``axes[0:3]`` the tool's x, y, z in the world frame: the desired position ``x_d`` in position mode,
    the desired velocity ``xdot_d`` in velocity mode. ``axes[3:6]``, when present, roll, pitch, yaw
    (used only when the controller has orientation enabled). Missing axes count as 0.
``buttons`` ``tuple[bool, ...]``
    Button 0 toggles the mode, button 1 toggles the chain driven (arm / end effector), each on its
    rising edge (the Controller's ``mode_button``/``chain_button`` change which index).
``sub`` ``(m,)`` in ``[-1, 1]`` or ``None``
    The end-effector sub-chain's own inputs (crane winch, gripper), one per sub-chain joint.
``mode``/``chain`` or ``None``
    An explicit mode (``"position"``/``"velocity"``) or chain (``"arm"``/``"end_effector"``) that sets
    the state outright (a scripted client knows what it wants; a joystick uses the buttons).

:class:`Mapping` scales ``x_ds = k_p * x_d + x_w`` (eq. 1) and ``xdot_ds = k_v * xdot_d`` (eq. 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dhkit.errors import InvalidParameterError

MODES = ("position", "velocity")
CHAINS = ("arm", "end_effector")
VELOCITY_HEADROOM = 0.5  # default k_v uses half the typical achievable tool speed, so the limits rarely bite
KV_SAMPLES = 256  # seeded configurations used to estimate the typical achievable tool speed


def _frozen(value, n: int, what: str, *, positive: bool = False) -> np.ndarray:
    """A read-only float array of shape ``(n,)``; a scalar is broadcast."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InvalidParameterError(f"{what} has shape {arr.shape}; expected ({n},) or a scalar")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{what} has a non-finite value: {arr.tolist()}")
    if positive and np.any(arr < 0):
        raise InvalidParameterError(f"{what} must be >= 0, got {arr.tolist()}")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ControlInput:
    """One input vector ``s`` (see the module docstring for the layout). Shapes: ``axes`` ``(k,)``."""

    axes: np.ndarray
    buttons: tuple[bool, ...] = ()
    sub: np.ndarray | None = None
    mode: str | None = None
    chain: str | None = None

    def __post_init__(self):
        axes = np.asarray(self.axes, dtype=float).reshape(-1)
        if not np.all(np.isfinite(axes)):
            raise InvalidParameterError(f"axes has a non-finite value: {axes.tolist()}")
        axes = np.clip(axes, -1.0, 1.0)  # the layout says [-1, 1]; never trust more than that
        axes.setflags(write=False)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "buttons", tuple(bool(b) for b in self.buttons))
        if self.sub is not None:
            sub = np.asarray(self.sub, dtype=float).reshape(-1)
            if not np.all(np.isfinite(sub)):
                raise InvalidParameterError(f"sub has a non-finite value: {sub.tolist()}")
            sub = np.clip(sub, -1.0, 1.0)
            sub.setflags(write=False)
            object.__setattr__(self, "sub", sub)
        if self.mode is not None and self.mode not in MODES:
            raise InvalidParameterError(f"mode '{self.mode}' is not one of {', '.join(MODES)}")
        if self.chain is not None and self.chain not in CHAINS:
            raise InvalidParameterError(f"chain '{self.chain}' is not one of {', '.join(CHAINS)}")

    def axis(self, start: int, count: int) -> np.ndarray:
        """``axes[start:start + count]`` padded with zeros, ``(count,)``."""
        out = np.zeros(count)
        part = self.axes[start : start + count]
        out[: part.size] = part
        return out

    @property
    def has_orientation(self) -> bool:
        return self.axes.size >= 6

    def button(self, index: int) -> bool:
        return index < len(self.buttons) and self.buttons[index]

    @classmethod
    def coerce(cls, s) -> ControlInput:
        """``s`` as a :class:`ControlInput`: an instance, or a bare axes array (no buttons)."""
        return s if isinstance(s, ControlInput) else cls(axes=s)


NEUTRAL = ControlInput(axes=np.zeros(3))


@dataclass(frozen=True)
class Mapping:
    """Scaling of the unit input to the robot (eq. 1, 2), per world axis, and of the sub-chain inputs.

    Shapes: ``k_p``, ``x_w``, ``k_v`` ``(3,)``; ``sub_center``, ``sub_span``, ``sub_speed`` ``(m,)``
    (``m = 0`` for a robot without an end-effector sub-chain).

    - ``k_p`` [m per unit input], ``x_w`` [m]: position mode ``x_ds = k_p * axes[0:3] + x_w``.
    - ``k_v`` [m/s per unit input]: velocity mode ``xdot_ds = k_v * axes[0:3]``.
    - ``rpy_w`` [rad], ``k_r`` [rad per unit]: position-mode orientation ``rpy = rpy_w + k_r * axes[3:6]``.
    - ``k_w`` [rad/s per unit]: velocity-mode orientation rate.
    - sub-chain: position mode ``q_sub = sub_center + sub_span * v``; velocity mode
      ``qdot_sub = sub_speed * v`` (joint units: rad, m, rad/s, m/s).
    """

    k_p: np.ndarray
    x_w: np.ndarray
    k_v: np.ndarray
    rpy_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    k_r: float = np.pi / 4
    k_w: float = np.pi / 8
    sub_center: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sub_span: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sub_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        object.__setattr__(self, "k_p", _frozen(self.k_p, 3, "k_p", positive=True))
        object.__setattr__(self, "x_w", _frozen(self.x_w, 3, "x_w"))
        object.__setattr__(self, "k_v", _frozen(self.k_v, 3, "k_v", positive=True))
        object.__setattr__(self, "rpy_w", _frozen(self.rpy_w, 3, "rpy_w"))
        for name in ("k_r", "k_w"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value >= 0):
                raise InvalidParameterError(f"{name} must be a finite value >= 0, got {value}")
            object.__setattr__(self, name, value)
        m = np.asarray(self.sub_center).size
        for name in ("sub_center", "sub_span", "sub_speed"):
            object.__setattr__(
                self, name, _frozen(getattr(self, name), m, name, positive=name != "sub_center")
            )

    # ---- eq. (1) and (2) ---------------------------------------------------------------------------
    def position(self, x_d) -> np.ndarray:
        """``x_ds = k_p * x_d + x_w`` ``(3,)`` [m] for a unit input ``x_d`` ``(3,)``."""
        return self.k_p * np.asarray(x_d, dtype=float) + self.x_w

    def velocity(self, xdot_d) -> np.ndarray:
        """``xdot_ds = k_v * xdot_d`` ``(3,)`` [m/s] for a unit input ``xdot_d`` ``(3,)``."""
        return self.k_v * np.asarray(xdot_d, dtype=float)

    def input_for(self, x_ds) -> np.ndarray:
        """The unit input that maps to the world position ``x_ds`` (the inverse of eq. 1), ``(3,)``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.k_p > 0, (np.asarray(x_ds, dtype=float) - self.x_w) / self.k_p, 0.0)

    def replace(self, **changes) -> Mapping:
        """A copy with some fields changed (how the server changes the mapping at run time)."""
        return replace(self, **changes)

    def to_json(self) -> dict:
        return {
            "k_p": self.k_p.tolist(),
            "x_w": self.x_w.tolist(),
            "k_v": self.k_v.tolist(),
            "rpy_w": self.rpy_w.tolist(),
            "k_r": self.k_r,
            "k_w": self.k_w,
            "sub_center": self.sub_center.tolist(),
            "sub_span": self.sub_span.tolist(),
            "sub_speed": self.sub_speed.tolist(),
        }

    # ---- defaults from the robot -------------------------------------------------------------------
    @classmethod
    def for_robot(cls, robot, *, origin: str = "dexterous", **overrides) -> Mapping:
        """Defaults derived from the robot's workspace and joint velocity limits.

        - ``x_w``: by default (``origin="dexterous"``) the tool point of the best-conditioned of
          seeded configurations in the middle half of every joint range, so that the stick's centre is
          a comfortable working point away from the limits. The box centre (``"center"``) is often
          unreachable (a crane's mast, a SCARA's inner disc) and a path around it would need a full
          turn of a base joint limited to less than 360 degrees; ``"home"`` is the tool at home;
        - ``k_p``: half the box extent, so the unit stick spans a box the size of the workspace;
        - ``k_v``: half the median tool speed the joints reach along the slowest axis
          (:func:`default_tool_speed`), the same on every axis so a circle stays a circle;
        - sub-chain: centred on its home (the file's ``home``, else mid-range) with a span that reaches the
          farther limit (the nearer one is clamped), and its joint velocity limits.
        """
        ws = robot.workspace
        if origin == "dexterous":
            x_w = dexterous_point(robot)
        elif origin == "center":
            x_w = ws.center
        elif origin == "home":
            x_w = robot.fk_batch(robot.home[None])[0]
        else:
            raise InvalidParameterError(f"origin '{origin}' is not one of dexterous, center, home")
        values = {"k_p": 0.5 * ws.extent, "x_w": x_w, "k_v": default_tool_speed(robot)}
        values["rpy_w"] = working_orientation(robot, origin)
        sub = robot.end_effector
        if sub is not None:
            values.update(
                sub_center=sub.home,
                sub_span=np.maximum(sub.home - sub.lower, sub.upper - sub.home),
                sub_speed=sub.velocity_limit,
            )
        values.update(overrides)
        return cls(**values)


def default_tool_speed(robot, samples: int = KV_SAMPLES, seed: int = 0) -> float:
    """A tool speed [m/s] the joints can comfortably produce along every axis of the workspace.

    At seeded random configurations, the speed along each world axis that the minimum-norm joint
    velocities (in range-normalised joints, as the solvers see them) reach before the first joint hits
    its velocity limit; the median per axis, the slowest axis, times ``VELOCITY_HEADROOM``.
    """
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(samples, robot.n))
    _, jac = robot.position_jacobian_batch(qs)  # (N, 3, n)
    span = np.maximum(robot.upper - robot.lower, 1e-9)
    per_unit = np.linalg.pinv(jac * span) * span[None, :, None]  # (N, n, 3) joint rate per unit tool speed
    with np.errstate(divide="ignore"):
        speed = 1.0 / np.max(np.abs(per_unit) / robot.velocity_limit[None, :, None], axis=1)  # (N, 3)
    typical = np.median(speed, axis=0)
    moving = typical[np.isfinite(typical) & (typical > 1e-9)]  # a planar robot cannot move along one axis
    return float(VELOCITY_HEADROOM * moving.min()) if moving.size else 0.0


def working_orientation(robot, origin: str = "dexterous") -> np.ndarray:
    """The default ``rpy_w`` ``(3,)`` [rad]: the tool's roll-pitch-yaw in the configuration whose tool
    point is ``x_w`` (the dexterous one; at home for ``origin="home"``), so that a 6-DOF input at rest
    asks for an orientation the arm has there, not for the world's axes."""
    from dhkit.model.dh import matrix_rpy

    q = robot.home if origin == "home" else dexterous_configuration(robot)
    return matrix_rpy(robot.fk_batch_transforms(q[None])[0, :3, :3])


def dexterous_configuration(robot, samples: int = 4096, seed: int = 0) -> np.ndarray:
    """The best-conditioned ``(n,)`` of seeded configurations in the middle half of every joint range.

    Conditioning is the position Jacobian's manipulability ``sqrt(det(J J^T))`` with joints scaled by
    their range and positions by the workspace diagonal, so revolute and prismatic joints, a youBot and
    a crane compare alike. A good place to start a scripted path from.
    """
    rng = np.random.default_rng(seed)
    span = robot.upper - robot.lower
    qs = rng.uniform(robot.lower + 0.25 * span, robot.upper - 0.25 * span, size=(samples, robot.n))
    _, jac = robot.position_jacobian_batch(qs)
    jac_n = jac * span[None, None, :] / robot.workspace.scale
    gram = jac_n @ np.transpose(jac_n, (0, 2, 1))
    if robot.n < 3:  # fewer joints than axes: det is 0 everywhere; use the joint-space Gram instead
        gram = np.transpose(jac_n, (0, 2, 1)) @ jac_n
    score = np.sqrt(np.abs(np.linalg.det(gram)))
    return qs[int(np.argmax(score))].copy()


def dexterous_point(robot) -> np.ndarray:
    """The tool point ``(3,)`` [m] of :func:`dexterous_configuration`: the default ``x_w``."""
    return robot.fk_batch(dexterous_configuration(robot)[None])[0]
