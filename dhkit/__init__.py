"""dhkit: drive any crane or robot arm described by a D-H table from one universal input device."""

from dhkit.errors import DHKitError
from dhkit.model import Robot, Workspace, load_robot, robot_from_string, shipped_robots

__version__ = "0.1.0"
__all__ = ["DHKitError", "Robot", "Workspace", "load_robot", "robot_from_string", "shipped_robots",
           "__version__"]
