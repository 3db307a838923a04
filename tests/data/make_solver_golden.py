"""Writes solver_golden_unweighted.json: every solver's answers on fixed targets, bit for bit (float.hex).

Run once with the code from *before* the per-axis weights were added (the main branch), so that
tests/test_solvers_base_weights.py can prove the default weights (1, 1, 1) change no answer::

    PYTHONPATH=/path/to/main /path/to/main/.venv/bin/python tests/data/make_solver_golden.py OUT.json
"""

from __future__ import annotations

import json
import sys

import numpy as np

# The settings make every solve independent of the machine's speed (no deadline is ever reached).
SETTINGS = {
    "ga": {"max_generations": 25, "time_limit": 1000.0},
    "memetic": {"time_limit": 1000.0},
    "memetic-numpy": {"time_limit": 1000.0, "compiled": False},
    "dls": {"restarts": 3, "time_limit": 1000.0},
    "placo": {"time_limit": 1000.0},
    "placo-best": {"restarts": 3, "time_limit": 1000.0},
}
ROBOTS = ("youbot", "knuckle", "puma560")


def targets(robot) -> np.ndarray:
    """Four targets inside the workspace box, two well outside it (seeded)."""
    ws = robot.workspace
    rng = np.random.default_rng(7)
    inside = ws.lower + ws.extent * rng.uniform(0.2, 0.8, size=(4, 3))
    outside = np.stack([ws.upper + 0.25 * ws.extent, ws.lower - np.array([0.1, 0.3, 0.2]) * ws.extent])
    return np.concatenate([inside, outside])


def answers(make) -> dict:
    """``make(solver_key, robot)`` -> solver; the q of each solve (warm along the targets, then two
    velocity steps), as hex floats."""
    import re
    from importlib.resources import files

    from dhkit.model.robot import robot_from_string

    out = {}
    for robot_name in ROBOTS:
        # without the file's home="..." (added later: the knuckle parks elsewhere), the robot these were recorded on
        text = re.sub(r'\s+home="[^"]*"', "", (files("dhkit.robots") / f"{robot_name}.xml").read_text())
        robot = robot_from_string(text, f"{robot_name}.xml")
        for key in SETTINGS:
            solver = make(key, robot)
            qs = [solver.position(t).q for t in targets(robot)]
            q = qs[0]
            for xdot in (np.array([0.05, 0.0, -0.02]), np.array([0.0, 0.03, 0.04])):
                q = solver.velocity(q, xdot * robot.workspace.scale, 0.02).q
                qs.append(q)
            out[f"{robot_name}/{key}"] = [[float(v).hex() for v in q] for q in qs]
    return out


def make_default(key: str, robot):
    from dhkit.solvers import make_solver

    return make_solver(key.replace("-numpy", ""), robot, seed=3, **SETTINGS[key])


if __name__ == "__main__":
    json.dump(answers(make_default), open(sys.argv[1], "w"), indent=0)
