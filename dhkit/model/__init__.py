"""Robots from D-H files: parsing, the chain maths, Pinocchio, URDF and workspace."""

from dhkit.model.robot import Chain, Robot, SubChain, load_robot, robot_from_string, shipped_robots
from dhkit.model.workspace import Workspace

__all__ = ["Chain", "Robot", "SubChain", "Workspace", "load_robot", "robot_from_string", "shipped_robots"]
