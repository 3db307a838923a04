"""The task-oriented cost: per-axis weights of the position error (w_x, w_y, w_z) in every solver.

* the default (1, 1, 1) changes no answer, bit for bit, against answers recorded before the weights
  existed (tests/data/solver_golden_unweighted.json, written by tests/data/make_solver_golden.py);
* on targets outside the workspace (where weights change the answer) a larger w_z gives a smaller
  |dz| and a larger horizontal error, for every solver, on arms the weights were not tuned on;
* ``success`` means the weighted error |W e| (W = diag(w) / max(w)) within the tolerance;
* bad weights are refused with one clear line, by every solver and by every command's --weights.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.solvers import base, make_solver
from dhkit.solvers.base import Solver, available_solvers, parse_weights
from dhkit_cli.main import app
from tests.solverutil import deterministic_settings

DATA = Path(__file__).parent / "data"
BUILTIN = sorted(base._BUILTIN)
SETTINGS = deterministic_settings(ga_generations=150, dls_restarts=3)  # no solve reaches a deadline


def _make(key: str, robot, **params) -> Solver:
    return make_solver(key.replace("-numpy", ""), robot, seed=3, **{**SETTINGS[key], **params})


def test_every_registered_solver_is_covered():
    assert set(BUILTIN) <= {key.replace("-numpy", "") for key in SETTINGS}
    assert set(BUILTIN) <= set(available_solvers())


# ---- defaults: bit-identical to the answers before the weights ------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("weights", [None, (1, 1, 1), "2,2,2"])
def test_default_weights_give_the_same_answers_as_before(weights):
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_solver_golden", DATA / "make_solver_golden.py")
    golden_mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(golden_mod)
    golden = json.loads((DATA / "solver_golden_unweighted.json").read_text())
    extra = {} if weights is None else {"weights": weights}
    if weights is not None and weights != (1, 1, 1):  # one robot is enough for the equal-weights spelling
        golden_mod.ROBOTS = ("puma560",)
        golden = {k: v for k, v in golden.items() if k.startswith("puma560/")}
    # zones=False: the knuckle now ships with keep-out zones, which rightly change its answers (the golden
    # answers predate them); the youBot and the PUMA have none, so there zones=True is the same code path
    answers = golden_mod.answers(lambda key, robot: make_solver(key.replace("-numpy", ""), robot, seed=3,
                                                                **golden_mod.SETTINGS[key], **extra,
                                                                zones=False))
    assert answers.keys() == golden.keys()
    for key, qs in golden.items():  # recorded on this machine's numpy/numba: 1e-9 rad absorbs another CPU's last bit
        def floats(values):  # the recording keeps exact floats as hex strings
            return np.array([float.fromhex(v) if isinstance(v, str) else float(v) for v in np.ravel(values)])

        np.testing.assert_allclose(floats(answers[key]), floats(qs), rtol=0, atol=1e-9,
                                   err_msg=f"{key}: an answer changed with weights={weights!r}")


# ---- weights change the answer where the target is out of reach ------------------------------------------
def _outside(robot, count: int = 4, seed: int = 11) -> np.ndarray:
    """Targets outside the workspace box (beyond a corner region), seeded."""
    ws = robot.workspace
    rng = np.random.default_rng(seed)
    sides = np.where(rng.random((count, 3)) < 0.5, ws.lower, ws.upper)
    push = np.where(sides == ws.upper, 1.0, -1.0) * rng.uniform(0.15, 0.4, size=(count, 3)) * ws.extent
    return sides + push


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", ["puma560", "irb120"])
@pytest.mark.parametrize("key", list(SETTINGS))
def test_a_larger_w_z_trades_horizontal_error_for_vertical_accuracy(key, robot_name):
    robot = dhkit.load_robot(robot_name)
    targets = _outside(robot)
    scale = robot.workspace.scale
    dz, dxy = {}, {}
    for weights in [(1, 1, 1), (1, 1, 8)]:
        solver = _make(key, robot, weights=weights)
        errors = np.array([t - solver.position(t, q_seed=robot.home).position for t in targets])
        dz[weights], dxy[weights] = np.abs(errors[:, 2]), np.hypot(errors[:, 0], errors[:, 1])
    plain, heavy = (1, 1, 1), (1, 1, 8)
    assert np.all(dz[heavy] <= dz[plain] + 1e-3 * scale), (dz, key)
    assert dz[heavy].sum() < 0.7 * dz[plain].sum(), (dz, key)
    assert dxy[heavy].sum() > dxy[plain].sum(), (dxy, key)


@pytest.mark.parametrize("key", list(SETTINGS))
def test_weighted_error_is_reported_and_used_for_success(key, youbot):
    solver = _make(key, youbot, weights=(1, 1, 4))
    target = youbot.workspace.upper + 0.2 * youbot.workspace.extent
    res = solver.position(target)
    e = target - res.position
    assert res.weighted_error == pytest.approx(np.linalg.norm(e * [0.25, 0.25, 1.0]), rel=1e-12)
    assert res.success is False and res.to_json()["weighted_error"] == res.weighted_error
    assert make_solver(key.replace("-numpy", ""), youbot).position(target).weighted_error is None


class _Fixed(Solver):
    """Answers the seed: the success rule alone is under test."""

    name = "fixed"

    def _solve(self, request):
        return request.q_seed, 0, "converged"


def test_success_means_the_weighted_error_within_the_tolerance(youbot):
    q = youbot.clamp(youbot.home)
    p = youbot.position(q)
    off = p + np.array([0.003, 0.0, 0.0005])  # x 3 mm, z 0.5 mm
    plain = _Fixed(youbot).position(off, q_seed=q)
    vertical = _Fixed(youbot, weights=(1, 1, 4)).position(off, q_seed=q)  # x may be 4 mm off
    strict_x = _Fixed(youbot, weights=(4, 1, 1)).position(off, q_seed=q)
    assert not plain.success and plain.weighted_error is None
    assert vertical.success and vertical.weighted_error == pytest.approx(np.hypot(0.00075, 0.0005))
    assert not strict_x.success and strict_x.error == plain.error  # error stays the Euclidean |e|


# ---- bad weights: one clear line ---------------------------------------------------------------------------
BAD = [(0, 1, 1), (-1, 1, 1), (float("nan"), 1, 1), (float("inf"), 1, 1), (1, 1), (1, 2, 3, 4), "a,b,c", "1,,", None]


@pytest.mark.parametrize("name", BUILTIN)
@pytest.mark.parametrize("weights", BAD)
def test_bad_weights_are_refused_by_every_solver(name, weights, youbot):
    with pytest.raises(InvalidParameterError) as info:
        make_solver(name, youbot, weights=weights)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{name}: weights must be 3 positive finite numbers")


def test_weights_accept_strings_and_keep_the_given_values():
    assert parse_weights("1,1,4").tolist() == [1.0, 1.0, 4.0]
    assert parse_weights("1;2;0.5").tolist() == [1.0, 2.0, 0.5]
    assert parse_weights([1, 1, 4]).flags.writeable is False


runner = CliRunner()


@pytest.mark.parametrize("command", [
    ["serve", "--robot", "youbot", "--port", "0"],
    ["run", "--robot", "youbot", "--headless", "--duration", "0.1"],
    ["grid-report", "--robot", "youbot", "--n", "2"],
    ["track-report", "--robot", "youbot"],
    ["bench", "--robot", "youbot", "--quick"],
])
@pytest.mark.parametrize("text", ["1,0,1", "1,1", "x,1,1", "1,1,inf"])
def test_bad_weights_option_is_one_red_line_and_exit_1(command, text, tmp_path):
    extra = ["--out", str(tmp_path)] if "report" in command[0] else []
    result = runner.invoke(app, [*command, *extra, "--weights", text])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "--weights must be 3 positive finite numbers" in lines[0], result.output


def test_grid_report_records_the_weights(tmp_path, monkeypatch):
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path / "cache"))
    result = runner.invoke(app, ["grid-report", "--robot", "youbot", "--solver", "dls", "--n", "2",
                                 "--weights", "1,1,4", "--out", str(tmp_path / "g"), "--json"])
    assert result.exit_code == 0, result.output
    run = json.loads(result.output[result.output.index("{"):])["runs"][0]
    assert run["settings"]["weights"] == [1.0, 1.0, 4.0] and run["settings"]["params"]["weights"] == "1;1;4"
    summary = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert summary["settings"]["weights"] == [1.0, 1.0, 4.0]


def test_track_report_records_the_weights(tmp_path):
    result = runner.invoke(app, ["track-report", "--robot", "youbot", "--solver", "dls", "--duration", "0.5",
                                 "--weights", "2,2,1", "--out", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output[result.output.index("{"):])
    assert summary["settings"]["weights"] == [2.0, 2.0, 1.0] and summary["settings"]["params"]["weights"] == "2;2;1"


def test_bench_labels_record_the_weights():
    from dhkit.solvers.spec import solver_spec, spec_with_weights

    assert spec_with_weights("dls", "1;1;4") == "dls:weights=1;1;4"
    assert spec_with_weights("ga:refresh=False", (1, 1, 4)) == "ga:refresh=False,weights=1;1;4"
    name, params = solver_spec("ga:refresh=False,weights=1;1;4")
    assert make_solver(name, dhkit.load_robot("youbot"), **params).weights.tolist() == [1.0, 1.0, 4.0]
