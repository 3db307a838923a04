"""dhkit.control: the paper's control step without sockets (mapping, controller, simulated joints)."""

from dhkit.control.actuators import SimulatedActuators
from dhkit.control.controller import Command, Controller
from dhkit.control.mapping import CHAINS, MODES, NEUTRAL, ControlInput, Mapping

__all__ = ["CHAINS", "MODES", "NEUTRAL", "Command", "ControlInput", "Controller", "Mapping",
           "SimulatedActuators"]
