"""The tick's first stages: what the tool is asked. The input through the mapping, anti-sway, the at-sea target.

Each acts only on an input tick whose chain is the arm (a hold, or the arm held while the chain is the end
effector, asks the tool for nothing: the stage hands the tick on unchanged).
"""

from __future__ import annotations

import numpy as np

from dhkit.control.stages import CompensatorStage, SetupStage
from dhkit.control.tick import Tick


def _asks_the_tool(tick: Tick) -> bool:
    return tick.source == "input" and tick.chain == "arm"


class InputStage(SetupStage):
    """The input ``s`` scaled by the :class:`~dhkit.control.mapping.Mapping` (the paper's eq. 1 or 2): the
    target ``x_ds`` (position mode) or the velocity ``xdot_ds`` (velocity mode), and the orientation
    (``axes[3:6]`` when the controller's ``orientation`` is on and the input has them): the roll-pitch-yaw
    target (position mode) or its rate (velocity mode). No state."""

    name = "input"

    def run(self, tick: Tick) -> Tick:
        if not _asks_the_tool(tick):
            return tick
        s, m = tick.s, self.setup.mapping
        orientation = bool(self.setup.orientation and s.has_orientation)
        if tick.mode == "position":
            rpy = m.rpy_w + m.k_r * s.axis(3, 3) if orientation else None
            return tick.replace(target=m.position(s.axis(0, 3)), rpy=rpy, orientation=orientation)
        rate = m.k_w * s.axis(3, 3) if orientation else np.zeros(3)
        return tick.replace(xdot=m.velocity(s.axis(0, 3)), rate=rate, orientation=orientation)


class AntiSwayStage(SetupStage):
    """The tip command shaped or damped against the hook's swing (:class:`~dhkit.control.shaping.AntiSway`).

    On an input tick it reads the rope length from the measured winch joint (also while the chain is the end
    effector), then shapes the target (position mode) or the velocity. A hold does nothing: the shaper's
    history keeps its last input. State: the anti-sway's shaper history and feedback offset."""

    name = "anti_sway"

    def reset(self) -> None:
        if self.setup.anti_sway is not None:
            self.setup.anti_sway.reset()

    def run(self, tick: Tick) -> Tick:
        sway = self.setup.anti_sway
        if sway is None or tick.source == "hold":
            return tick
        if tick.sub_actual is not None and self.setup.robot.end_effector is not None:
            sway.set_rope(float(tick.sub_actual[0]))
        if not _asks_the_tool(tick):
            return tick
        if tick.mode == "position":
            return tick.replace(target=sway.target(tick.target, tick.t, tick.dt))
        return tick.replace(xdot=sway.velocity(tick.xdot, tick.t, tick.dt))


class SeaTargetStage(CompensatorStage):
    """At sea: the operator's earth-frame target (or velocity, with the base's motion as feed-forward) in the
    moving base frame, for the end of the tick (:meth:`~dhkit.control.compensation.Compensator.target`,
    ``velocity``; the authority's gains). A hold does nothing. State: the compensator's earth goal and gains
    (its vessel pose stream is an input, kept by ``reset``)."""

    name = "sea_target"

    def run(self, tick: Tick) -> Tick:
        comp = self.setup.compensation
        if comp is None or not _asks_the_tool(tick):
            return tick
        if tick.mode == "position":
            return tick.replace(target=comp.target(tick.target, tick.t, tick.dt))
        x_a = self.setup.robot.fk_batch(tick.theta_a[None])[0]
        return tick.replace(xdot=comp.velocity(tick.xdot, x_a, tick.t, tick.dt))


__all__ = ["AntiSwayStage", "InputStage", "SeaTargetStage"]
