"""The grid report: the grid, seeding and order independence, CSV/JSON against the solver, plots and HTML."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.model.workspace import snake_order
from dhkit.reports import grid as gridmod
from dhkit.reports.grid import solve_grid, target_seed
from dhkit.reports.grid_files import read_csv, write_comparison, write_report
from dhkit.reports.reference import REACHABLE_TOLERANCE, reference
from dhkit.solvers import base
from dhkit.solvers.base import Solver, make_solver


class TinySolver(Solver):
    """Best of 64 draws from the solver's RNG (and the seed): fast, and its answer depends on the seeding."""

    name = "tiny"

    def _solve(self, request):
        qs = self.rng.uniform(self.robot.lower, self.robot.upper, size=(64, self.robot.n))
        qs[0] = request.q_seed
        err = np.linalg.norm(self.robot.fk_batch(qs) - request.target, axis=1)
        return qs[int(np.argmin(err))], 64, "sampled"


@pytest.fixture(autouse=True)
def tiny_and_cache(monkeypatch, tmp_path_factory):
    monkeypatch.setitem(base._BUILTIN, "tiny", f"{__name__}:TinySolver")
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def scara():
    return dhkit.load_robot("scara")


@pytest.mark.parametrize("name", ["knuckle", "scara", "youbot"])
@pytest.mark.parametrize("n", [2, 3, 8])
def test_grid_count_spacing_and_corners(name, n):
    ws = dhkit.load_robot(name).workspace
    g = ws.grid(n)
    assert g.shape == (n**3, 3)
    for axis in range(3):
        values = np.unique(g[:, axis])
        assert values.size == n
        np.testing.assert_allclose(np.diff(values), ws.extent[axis] / (n - 1), rtol=1e-9)
        assert values[0] == pytest.approx(ws.lower[axis]) and values[-1] == pytest.approx(ws.upper[axis])
    corners = np.array([[x, y, z] for x in (ws.lower[0], ws.upper[0]) for y in (ws.lower[1], ws.upper[1])
                        for z in (ws.lower[2], ws.upper[2])])
    for c in corners:
        assert np.min(np.linalg.norm(g - c, axis=1)) < 1e-12


@pytest.mark.parametrize("n", [2, 3, 5])
def test_snake_order_is_a_path_through_neighbours(n):
    order = snake_order(n)
    assert sorted(order.tolist()) == list(range(n**3))
    ijk = np.stack(np.unravel_index(order, (n, n, n)), axis=1)
    steps = np.abs(np.diff(ijk, axis=0)).sum(axis=1)
    assert np.all(steps == 1)


def test_results_match_the_solver_and_files_match_the_results(scara, tmp_path):
    seed = 7
    result = solve_grid(scara, "tiny", n=3, seed=seed)
    targets = scara.workspace.grid(3)
    np.testing.assert_array_equal(result.targets, targets)
    # each target: a fresh RNG from (seed, index), the result of a solver reset before it
    solver = make_solver("tiny", scara, seed=seed)
    for i in (0, 13, 26):
        solver.reset()
        solver.rng = np.random.default_rng(target_seed(seed, i))
        res = solver.position(targets[i])
        np.testing.assert_array_equal(result.q[i], res.q)
        assert result.error[i] == res.error
    ref = reference(scara, targets)
    np.testing.assert_array_equal(result.best, ref.error)
    np.testing.assert_array_equal(result.reachable, ref.error < REACHABLE_TOLERANCE)
    assert np.all(result.excess >= -1e-9)  # the reference is at least as good as the solver

    files = write_report(result, tmp_path)
    rows = read_csv(files["csv"])
    header = list(rows[0])
    names = [f"q_{j}" for j in scara.joint_names]
    assert header[:3 + len(names) + 4] == ["x", "y", "z", *names, "error", "best", "time_s", "reachable"]
    assert len(rows) == 27
    for i, row in enumerate(rows):
        np.testing.assert_array_equal([float(row[c]) for c in ("x", "y", "z")], targets[i])
        np.testing.assert_array_equal([float(row[c]) for c in names], result.q[i])
        assert float(row["error"]) == result.error[i] and float(row["best"]) == result.best[i]
        assert float(row["time_s"]) == result.time_s[i]
        assert row["reachable"] == str(bool(result.reachable[i]))
    summary = json.loads(files["summary"].read_text())
    assert summary["targets"] == 27 and summary["n"] == 3 and summary["seed"] == seed
    assert summary["reachable"] == int(result.reachable.sum())
    assert summary["within_1mm_of_best"] == int((result.error - result.best <= 1e-3).sum())
    assert summary["success"] == int((result.error <= 1e-3).sum())
    assert summary["error_m"]["max"] == pytest.approx(result.error.max())
    assert summary["limit_violations"] == 0
    assert summary["settings"]["name"] == "tiny" and summary["solver"] == "tiny"


def test_plots_and_html_are_written_and_self_contained(scara, tmp_path):
    result = solve_grid(scara, "tiny", n=3)
    files = write_report(result, tmp_path)
    for key in ("scatter", "excess", "times"):
        data = files[key].read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    page = files["html"].read_text()
    assert page.count("data:image/png;base64,") == 3
    assert "<script" not in page and 'src="http' not in page and "href=\"http" not in page
    assert "scara" in page and "tiny" in page


def test_same_seed_same_numbers_other_seed_other_numbers(scara):
    a = solve_grid(scara, "tiny", n=2, seed=3)
    b = solve_grid(scara, "tiny", n=2, seed=3)
    c = solve_grid(scara, "tiny", n=2, seed=4)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.error, b.error)
    assert not np.array_equal(a.q, c.q)


def test_order_does_not_matter_in_a_cold_run(scara, monkeypatch):
    """Solving the targets in reverse chunks gives the same numbers: each target is seeded by its index."""
    forward = solve_grid(scara, "tiny", n=3, seed=1)
    original = gridmod._solve_cold

    def reversed_cold(robot, solver, targets, indices, seed):
        return original(robot, solver, targets, indices[::-1], seed)[::-1]

    monkeypatch.setattr(gridmod, "_solve_cold", reversed_cold)
    backward = solve_grid(scara, "tiny", n=3, seed=1, chunk=5)
    np.testing.assert_array_equal(forward.q, backward.q)


def test_warm_run_follows_the_snake(scara, monkeypatch):
    seen = []
    original = TinySolver._solve

    def spy(self, request):
        seen.append((request.target.copy(), request.q_seed.copy()))
        return original(self, request)

    monkeypatch.setattr(TinySolver, "_solve", spy)
    result = solve_grid(scara, "tiny", n=3, warm=True)
    solves = seen[1:]  # the first is the throw-away warm-up
    targets = scara.workspace.grid(3)
    np.testing.assert_array_equal(np.array([t for t, _ in solves]), targets[snake_order(3)])
    order = snake_order(3)
    for k in range(1, len(order)):  # each solve starts from the previous solution
        np.testing.assert_array_equal(solves[k][1], result.q[order[k - 1]])
    assert result.warm and "warm" in result.settings_text()
    with pytest.raises(InvalidParameterError, match="one process"):
        solve_grid(scara, "tiny", n=2, warm=True, jobs=2)


def test_jobs_2_equals_jobs_1_with_a_real_solver(scara):
    params = {"time_limit": 30.0}  # never stopped by the clock, so the numbers cannot depend on it
    one = solve_grid(scara, "dls", n=3, seed=5, params=params)
    two = solve_grid(scara, "dls", n=3, seed=5, params=params, jobs=2, chunk=4)
    np.testing.assert_array_equal(one.q, two.q)
    np.testing.assert_array_equal(one.error, two.error)
    assert one.reason == two.reason
    assert one.summary()["within_1mm_of_best"] == two.summary()["within_1mm_of_best"]


def test_comparison_report(scara, tmp_path):
    youbot = dhkit.load_robot("youbot")
    runs = [solve_grid(scara, "tiny", n=2), solve_grid(youbot, "tiny", n=2)]
    for r in runs:
        write_report(r, tmp_path / f"{r.robot}-{r.solver}")
    files = write_comparison(runs, tmp_path)
    rows = json.loads(files["summary"].read_text())
    assert [(r["robot"], r["solver"]) for r in rows] == [("scara", "tiny"), ("youbot", "tiny")]
    assert files["plot"].stat().st_size > 5_000
    page = files["html"].read_text()
    assert page.count("data:image/png;base64,") == 3  # the comparison plot and each run's error cloud


def test_bad_arguments(scara):
    with pytest.raises(InvalidParameterError, match="n must be an integer from 2 to 40"):
        solve_grid(scara, "tiny", n=1)
    with pytest.raises(InvalidParameterError, match="jobs"):
        solve_grid(scara, "tiny", n=2, jobs=0)
    with pytest.raises(InvalidParameterError, match="reference has"):
        solve_grid(scara, "tiny", n=2, reference=reference(scara, scara.workspace.grid(3)))


class ReasonSolver(Solver):
    """Answers at home, stopping for its time limit with and without details."""

    name = "reasons"

    def _solve(self, request):
        self.calls = getattr(self, "calls", 0) + 1
        return request.q_seed, 1, "time_limit" if self.calls % 2 else "time_limit: after 3 restarts"


def test_summary_reasons_are_the_solvers_reason_words(scara):
    res = solve_grid(scara, ReasonSolver, n=2)
    s = res.summary()
    assert set(s["reasons"]) == {"time_limit"}  # the word before the details
    assert sum(s["reasons"].values()) == 8 and s["time_limit_hits"] == 8
    assert set(res.reason) <= {"time_limit", "time_limit: after 3 restarts"}
    assert gridmod.reason_kind("stationary: 3 restarts used") == "stationary"


def test_lengths_read_in_the_unit_that_fits():
    from dhkit.reports import html
    from dhkit.reports.units import duration_text, length_text

    assert length_text(1.055e-13) == "0 mm" and html._mm(1.055e-13) == "0 mm"  # below a µm: round-off
    assert length_text(0.129091) == "129 mm" and length_text(4.12e-4) == "0.412 mm"
    assert length_text(5.78) == "5.78 m" and length_text(11_400.0) == "11400 m"
    assert duration_text(1.38) == "1.38 s" and duration_text(0.02) == "20 ms"
    for v in np.logspace(-9, 5, 60):
        assert "e" not in length_text(v) and "e" not in duration_text(v)
