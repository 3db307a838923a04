"""Mapping solvers: one interface (the paper's eq. 3 and 4), chosen by name from a registry.

>>> from dhkit.solvers import make_solver
>>> solver = make_solver("memetic", robot, seed=0)      # or "ga", "dls", "placo", "placo-best", a plugin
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
from dhkit.solvers.spec import coerce_params, parse_solver_spec, parse_value, solver_spec, spec_with_weights

# The solver every command uses unless told otherwise (ik, serve, run, grid-report, track-report):
# the best one measured by benchmarks/generalise.py (see docs/solvers.md). Change it here only.
DEFAULT_SOLVER = "memetic"

__all__ = ["DEFAULT_SOLVER", "DEFAULT_TOLERANCE", "ENTRY_POINT_GROUP", "IKResult", "Solver", "SolveRequest",
           "available_solvers", "coerce_params", "get_solver_class", "make_solver", "parse_solver_spec", "parse_value",
           "solver_spec", "spec_with_weights"]
