"""A live run's plant: the plant, sea, MRU, compensation and frame choices checked and built, and its swing feed.

``dhkit run`` and ``dhkit view`` (``--plant``, ``--sea``, ``--mru``) and ``dhkit serve``
(``--compensation``, ``--frame``) take the same choices; the messages name the CLI's options, which
have the same names as the arguments here.
"""

from __future__ import annotations

from dataclasses import dataclass

from dhkit.errors import InvalidParameterError

PLANTS = ("kinematic", "mujoco")


@dataclass(frozen=True)
class AtSea:
    """The MuJoCo plant (on its vessel, or on fixed ground), the controller's compensator (None on fixed
    ground) and a one-line description for the banner."""

    plant: object  # dhkit.sim.plant.MujocoPlant
    compensator: object | None  # dhkit.control.compensation.Compensator
    description: str


def check_compensation(compensation: str, frame: str) -> None:
    """``--compensation`` one of off, tip, tip+winch and ``--frame`` earth or vessel, else one clear error."""
    from dhkit.control.compensation import FRAMES, MODES

    if compensation not in MODES:
        raise InvalidParameterError(f"--compensation '{compensation}' is not one of {', '.join(MODES)}")
    if frame not in FRAMES:
        raise InvalidParameterError(f"--frame '{frame}' is not one of {', '.join(FRAMES)}")


def compensator_for(robot, compensation: str, frame: str):
    """The controller's :class:`~dhkit.control.compensation.Compensator` for a robot on a vessel (None on fixed
    ground); in the vessel frame the operator commands relative to the deck, so nothing is compensated."""
    from dhkit.control.compensation import Compensator

    check_compensation(compensation, frame)
    if robot.mount is None:
        return None
    return Compensator(robot, compensation if frame == "earth" else "off", frame)


def at_sea_setup(robot, plant: str, sea: str | None, compensation: str = "off", frame: str = "earth",
                 mru: str | None = None) -> AtSea | None:
    """The plant a live run's view steps, or None for the kinematic joints on fixed ground.

    ``sea`` (:func:`dhkit.sea.options.parse_sea_option`) puts the robot's ``<mount>`` on a vessel moved by
    a JONSWAP sea or a vessel FMU; ``mru`` (:meth:`dhkit.sea.mru.MRUSpec.parse`) is the sensor the plant
    reports the vessel through. Every value is checked before the plant is built.
    """
    if plant not in PLANTS:
        raise InvalidParameterError(f"--plant '{plant}' is not one of {', '.join(PLANTS)}")
    if mru is not None and sea is None:
        raise InvalidParameterError("--mru needs --sea: without a vessel there is no motion to measure")
    check_compensation(compensation, frame)
    if sea is None and plant == "kinematic":
        return None
    from dhkit.sim.plant import MujocoPlant

    motion, description = None, "MuJoCo plant on fixed ground"
    if sea is not None:
        from dhkit.sea.options import parse_sea_option

        if robot.mount is None:
            raise InvalidParameterError(f"--sea: robot '{robot.name}' has no <mount>; it stands on fixed ground")
        option = parse_sea_option(sea)
        if option.fmu is not None:  # a vessel FMU (dhkit.fmi.seafmu)
            from dhkit.fmi.seafmu import motion_from_spec

            motion = motion_from_spec(option.fmu)
            where = motion.source
        else:
            from dhkit.sea.spectrum import wave_components
            from dhkit.sea.vessel import VesselMotion

            motion = VesselMotion(wave_components(option.state, option.seed))
            where = option.describe()
        description = f"{where}; compensation {compensation}, {frame} frame"
    spec = None
    if mru is not None:
        from dhkit.sea.mru import MRUSpec

        spec = MRUSpec.parse(mru)
        description += f"; MRU {spec.name}"
    return AtSea(MujocoPlant(robot, vessel=motion, mru=spec), compensator_for(robot, compensation, frame)
                 if motion is not None else None, description)


def with_swing(controller, plant, on_vessel=None):
    """A plant's MRU callback (``on_vessel(mru)``, or None) that also hands the controller the hook's swing,
    measured on the in-process plant (``--anti-sway feedback`` in ``dhkit run``)."""
    from dhkit.control.shaping import SwingMeasurement

    def feed(mru) -> None:
        if on_vessel is not None:
            on_vessel(mru)
        controller.receive_swing(SwingMeasurement.from_plant(plant.state()))

    return feed
