"""Fixtures shared across the test modules."""

from __future__ import annotations

import sys

import pytest

import dhkit


def pytest_configure(config):
    """Under pytest-xdist the controller compiles the memetic fast path and the keep-out kernels (numba,
    ``cache=True``) once, before the workers start: on a fresh clone each worker compiled them in its first
    test that used them (~50 s CPU on a loaded machine, twice at once, and every ``dhkit`` subprocess started
    before either had written the cache compiled them again). The workers and subprocesses then load them
    from the on-disk cache."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    from dhkit.solvers.base import make_solver

    robot = dhkit.load_robot("ur5e")
    solver = make_solver("memetic", robot)
    q = robot.lower + 0.4 * (robot.upper - robot.lower)
    solver.position(robot.position(q))  # the position path: refine
    solver.position(robot.fk(q), q_seed=robot.home)  # a full pose: pose_solve, refine_many (restarts)
    from dhkit.model.keepout_arrays import warm_up

    warm_up()  # the keep-out kernels (dhkit/model/keepout_core.py), the same way


@pytest.fixture(autouse=True)
def _switch_interval_restored():
    """A server (or ``dhkit run``) lowers the process's GIL switch interval (to 0.2 ms at 500 Hz) and leaves it
    so: every later threaded test of that worker ran with it, the tests depending on their order. Each test
    starts at the interval it found (isolation; test_net_server.py's CPU time was the same at 0.2 and 5 ms)."""
    before = sys.getswitchinterval()
    yield
    sys.setswitchinterval(before)


@pytest.fixture(scope="session")
def youbot():
    return dhkit.load_robot("youbot")


@pytest.fixture(scope="session")
def knuckle():
    return dhkit.load_robot("knuckle")


# ---- the memetic solver's archive, built once per robot and settings ------------------------------------
# Every memetic solver (the default of every command, controller and server) builds its archive (0.3-0.7 s
# idle) on its first solve. The build is deterministic (seeded) and its arrays are read-only, so the tests
# of one process share one archive per (robot, settings): what a solver answers is unchanged, bit for bit.
ARCHIVE_MEMO_BYTES = 64 * 2**20  # larger archives (a test of the memory bound) are built each time


@pytest.fixture(scope="session", autouse=True)
def _archives_built_once():
    from dhkit.model.fingerprint import fingerprint
    from dhkit.solvers.memetic import archive

    build, built = archive.build, {}

    def build_once(kin, size, seed, grid, neighbours, damping):
        robot = kin.robot
        spec = getattr(robot, "spec", None)
        if spec is None:
            return build(kin, size, seed, grid, neighbours, damping)
        ws = robot.workspace
        key = (type(robot), fingerprint(spec), robot.lower.tobytes(), robot.upper.tobytes(), ws.lower.tobytes(),
               ws.upper.tobytes(), kin.span.tobytes(), size, seed, grid, neighbours, damping)
        if key not in built:
            made = build(kin, size, seed, grid, neighbours, damping)
            nbytes = sum(a.nbytes for a in (made.optima, made.points, made.jacobians, made.axes))
            if nbytes > ARCHIVE_MEMO_BYTES:
                return made
            built[key] = made
        return built[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(archive, "build", build_once)
        yield


# ---- the browser (headless Chromium), one per test module -------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    """Debian's Chromium through playwright; skips, saying why, where it is missing."""
    from tests.browserutil import chromium, skip_without_chromium

    skip_without_chromium()
    with chromium() as b:
        yield b
