"""Simulated joints: what the headless view runs to turn commands into theta_a, thetadot_a.

Each joint follows its command within its velocity limit and its position limits. With ``lag``
(a first-order time constant [s]) it approaches the command exponentially instead of at once, like a
hydraulic crane joint: in position mode the position, in velocity mode the velocity.
"""

from __future__ import annotations

import numpy as np

from dhkit.errors import InvalidParameterError


class _Joints:
    """The state of one chain's simulated joints (arm or sub-chain)."""

    def __init__(self, lower, upper, velocity_limit, q0):
        self.lower, self.upper, self.limit = lower, upper, velocity_limit
        self.q = np.clip(np.array(q0, dtype=float), lower, upper)
        self.qdot = np.zeros_like(self.q)

    def step(self, mode: str, q_cmd, qdot_cmd, dt: float, lag: float | None) -> None:
        alpha = 1.0 if lag is None else 1.0 - np.exp(-dt / lag)  # exact discretisation of the lag
        if mode == "velocity" and qdot_cmd is not None:
            qdot = self.qdot + alpha * (np.asarray(qdot_cmd, dtype=float) - self.qdot)
            qdot = np.clip(qdot, -self.limit, self.limit)
        else:
            qdot = np.clip(alpha * (np.asarray(q_cmd, dtype=float) - self.q) / dt, -self.limit, self.limit)
        q = np.clip(self.q + qdot * dt, self.lower, self.upper)
        self.qdot = (q - self.q) / dt  # a joint stopped by its limit reports zero speed
        self.q = q


class SimulatedActuators:
    """The robot's joints (and its end-effector sub-chain) following :class:`Command` values.

    ``q0`` ``(n,)`` defaults to the robot's home; ``q_sub0`` ``(m,)`` to the sub-chain's mid-range.
    """

    def __init__(self, robot, lag: float | None = None, *, q0=None, q_sub0=None):
        if lag is not None and not (np.isfinite(lag) and lag > 0):
            raise InvalidParameterError(f"lag must be a time constant > 0 s or None, got {lag}")
        self.robot = robot
        self.lag = lag
        q0 = robot.home if q0 is None else robot.check_q(q0)
        self._arm = _Joints(robot.lower, robot.upper, robot.velocity_limit, q0)
        sub = robot.end_effector
        self._sub = None
        if sub is not None:
            q_sub0 = sub.home if q_sub0 is None else q_sub0
            self._sub = _Joints(sub.lower, sub.upper, sub.velocity_limit, q_sub0)

    @property
    def theta(self) -> np.ndarray:
        """Actual arm joints ``(n,)``."""
        return self._arm.q.copy()

    @property
    def thetadot(self) -> np.ndarray:
        return self._arm.qdot.copy()

    @property
    def theta_sub(self) -> np.ndarray | None:
        """Actual sub-chain joints ``(m,)``, or ``None`` without a sub-chain."""
        return None if self._sub is None else self._sub.q.copy()

    @property
    def thetadot_sub(self) -> np.ndarray | None:
        return None if self._sub is None else self._sub.qdot.copy()

    def tool_position(self) -> np.ndarray:
        """The arm's tool point ``(3,)`` [m] at the actual joints."""
        return self.robot.fk_batch(self._arm.q[None])[0]

    def hook_position(self) -> np.ndarray | None:
        """The sub-chain's tool point ``(3,)`` [m] (the crane's hook), or ``None``."""
        if self._sub is None:
            return None
        return self.robot.end_effector.pose(self.robot, self._arm.q, self._sub.q).tool_position

    def step(self, command, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``dt`` [s] following ``command`` (a :class:`~dhkit.control.controller.Command`).

        Returns ``(theta_a, thetadot_a)``, each ``(n,)``; the sub-chain is in ``theta_sub``.
        """
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidParameterError(f"dt must be a finite value > 0 s, got {dt}")
        if command is not None:
            self._arm.step(command.mode, command.q, command.qdot, dt, self.lag)
            if self._sub is not None and command.q_sub is not None:
                self._sub.step(command.mode, command.q_sub, command.qdot_sub, dt, self.lag)
        return self.theta, self.thetadot
