"""Fixtures shared across the test modules."""

from __future__ import annotations

import pytest

import dhkit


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
