"""The solver base class's clock: every built-in solver reads its time budget from ``Solver.clock``."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dhkit.solvers.base import make_solver

SOLVERS = ["ga", "memetic", "dls", "placo", "placo-best"]
JUMP = 1e9  # [s] the jumping clock's second reading: far past any budget


class JumpClock:
    """Reads 0 at the solve's start, then ``JUMP``: the budget is gone at the first check."""

    def __init__(self):
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        return 0.0 if self.reads == 1 else JUMP


class FrozenClock:
    """Always 0: a budget measured on it never runs out, however long the solve takes on the wall clock."""

    def __init__(self):
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        return 0.0


@pytest.fixture(scope="module")
def solvers(youbot):
    return {name: make_solver(name, youbot, seed=0) for name in SOLVERS}


@pytest.mark.parametrize("name", SOLVERS)
def test_a_clock_that_jumps_past_the_budget_stops_the_solve_at_once(solvers, youbot, name):
    solver = solvers[name]
    solver.reset()
    solver.clock = clock = JumpClock()
    try:
        far = youbot.position(youbot.home) + np.array([0.0, 0.0, 10.0])  # out of reach: no early "converged"
        res = solver.position(far, q_seed=youbot.home, time_limit=10.0)  # a 10 s budget on the wall clock
    finally:
        solver.clock = time.perf_counter
    assert res.reason.startswith("time_limit"), res.reason
    assert res.time_s == JUMP  # the base class measured the solve on the same clock
    # at once: no iteration after the first deadline check (the memetic solver's compiled fast path is not
    # cut, it is bounded by its fast_iterations); the clock read at the start, at a check and at the end
    assert res.iterations <= getattr(solver, "fast_iterations", 1) and clock.reads >= 3


@pytest.mark.parametrize("name", SOLVERS)
def test_a_frozen_clock_never_cuts_the_solve_whatever_the_wall_clock(solvers, youbot, name):
    solver = solvers[name]
    solver.reset()
    solver.clock = clock = FrozenClock()
    q = youbot.clamp(youbot.home + 0.3)
    try:
        # a budget of 1 ns: on the wall clock every solve would be cut at its first check
        res = solver.position(youbot.position(q), q_seed=youbot.home, time_limit=1e-9)
    finally:
        solver.clock = time.perf_counter
    assert res.reason.startswith("converged"), res.reason  # the GA's: its cost below 1 % of the workspace
    assert (res.success or name == "ga") and res.time_s == 0.0 and clock.reads >= 2
