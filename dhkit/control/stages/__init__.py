"""The controller's stages: one object per step of a tick, each owning its state (``reset()``) and ``run(tick)``.

The order they run in is written once, in :data:`dhkit.control.controller.STAGES`. Every stage follows
:class:`Stage`: ``run`` takes the :class:`~dhkit.control.tick.Tick` so far and returns the next one, and
never writes into an earlier stage or the controller's memory (the controller's commit does that);
``reset`` forgets everything the stage remembers of earlier ticks (the sensors' latest readings, the vessel
pose stream and the swing measurement, are inputs, not a stage's memory, and are kept). What the stages
read but do not own (robot, solver, mapping, compensator, anti-sway) is the controller's :class:`Setup`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from dhkit.control.mapping import Mapping
from dhkit.control.tick import Tick


class Stage(Protocol):
    """One step of the tick: ``name`` (as in ``STAGES``), ``run(tick) -> tick`` and ``reset()``."""

    name: str

    def run(self, tick: Tick) -> Tick: ...

    def reset(self) -> None: ...


@dataclass
class Setup:
    """What the controller is set up with, read by its stages, changed only between ticks (the controller's
    ``set_*`` methods): the robot, the solver, the :class:`Mapping`, ``orientation`` (the input drives the
    roll-pitch-yaw axes), ``time_budget`` [s] (None: half the tick), ``sub_axes`` (the axes that drive the
    sub-chain with the chain ``end_effector``), the at-sea ``compensation`` (a
    :class:`~dhkit.control.compensation.Compensator` or None) and ``anti_sway`` (an
    :class:`~dhkit.control.shaping.AntiSway` or None)."""

    robot: Any
    solver: Any
    mapping: Mapping
    orientation: bool
    time_budget: float | None
    sub_axes: tuple[int, ...]
    compensation: Any = None
    anti_sway: Any = None


class SetupStage:
    """The common part of the stages: the controller's :class:`Setup`, and no state (a stage with state
    overrides :meth:`reset`)."""

    name = ""

    def __init__(self, setup: Setup):
        self.setup = setup

    def reset(self) -> None:
        pass


class CompensatorStage(SetupStage):
    """A stage that uses the setup's compensator: its reset forgets what the ticks left in the compensator
    (:meth:`~dhkit.control.compensation.Compensator.reset_control`; shared by the at-sea stages, so each
    resets it)."""

    def reset(self) -> None:
        if self.setup.compensation is not None:
            self.setup.compensation.reset_control()


__all__ = ["CompensatorStage", "Setup", "SetupStage", "Stage"]
