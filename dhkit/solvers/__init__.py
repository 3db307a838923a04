"""Mapping solvers: one interface (the paper's eq. 3 and 4), chosen by name from a registry.

>>> from dhkit.solvers import make_solver
>>> solver = make_solver("dls", robot, seed=0)          # or "ga", "memetic", "placo", a plugin
>>> result = solver.position([0.3, 0.0, 0.4])            # IKResult: q, position, error, success...
"""

from dhkit.solvers.base import (
    DEFAULT_TOLERANCE,
    ENTRY_POINT_GROUP,
    IKResult,
    Solver,
    SolveRequest,
    available_solvers,
    get_solver_class,
    make_solver,
)

__all__ = ["DEFAULT_TOLERANCE", "ENTRY_POINT_GROUP", "IKResult", "Solver", "SolveRequest",
           "available_solvers", "get_solver_class", "make_solver"]
