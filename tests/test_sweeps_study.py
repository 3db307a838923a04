"""Study files: the issue's form parses, ranges expand, every error names file:line, key and valid values."""
# ruff: noqa: E501  (the table of bad files and their messages reads best one case per line)

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dhkit.sweeps.cells import study_cells
from dhkit.sweeps.runner import run_cell
from dhkit.sweeps.study import StudyError, key_lines, load_study, parse_study

ISSUE_FORM = """\
robots = ["scara", "youbot"]
modes = ["cold", "warm"]
seeds = [0, 1]
[targets]
grid = 8                  # the n^3 workspace grid
[[solvers]]
name = "ga"
population_size = [50, 125, 250]
mutation_rate = [0.005, 0.02]
[[solvers]]
name = "memetic"
"""


def test_the_issues_form_parses_into_cells():
    study = parse_study(ISSUE_FORM, "issue.toml")
    assert [s.spec for s in study.solvers][:2] == [
        "ga:mutation_rate=0.005,population_size=50",
        "ga:mutation_rate=0.02,population_size=50",
    ]
    assert len(study.solvers) == 7 and study.solvers[-1].spec == "memetic"
    assert study.swept == ("population_size", "mutation_rate")
    cells = study_cells(study)
    # 2 robots x 7 settings x 2 modes x 2 seeds x 512 targets in batches of 64
    assert len(cells) == 2 * 7 * 2 * 2 * 8
    assert len({c.key for c in cells}) == len(cells)
    assert sum(len(c.indices) for c in cells) == 2 * 7 * 2 * 2 * 512
    assert [c.key for c in study_cells(parse_study(ISSUE_FORM, "issue.toml"))] == [c.key for c in cells]  # stable
    warm = [c for c in cells if c.mode == "warm" and c.robot == "scara"][0]
    assert warm.indices[:3] == (0, 1, 2) and warm.indices[8] == 15  # the snake turns at the end of a row


def test_ranges_lists_and_scalars():
    study = parse_study(
        """
        robots = ["youbot"]
        [targets]
        random = 5
        [[solvers]]
        name = "ga"
        population_size = { start = 50, stop = 150, step = 50 }
        mutation_rate = { start = 0.01, stop = 0.03, num = 3 }
        max_generations = 5
        """
    )
    specs = [s.spec for s in study.solvers]
    assert len(specs) == 9
    assert "ga:max_generations=5,mutation_rate=0.02,population_size=150" in specs
    assert study.modes == ("cold",) and study.seeds == (0,)
    points = study_cells(study)[0].points
    assert points.shape == (5, 3)


def _error(text: str) -> str:
    with pytest.raises(StudyError) as info:
        parse_study(text, "bad.toml")
    return str(info.value)


BASE = 'robots = ["youbot"]\n[targets]\ngrid = 2\n[[solvers]]\nname = "dls"\n'


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('robots = ["youbot"]\nmodez = ["cold"]\n' + BASE[20:], "bad.toml:2: modez: unknown key; valid: name"),
        ('robots = ["youbot"]\nmodes = ["hot"]\n' + BASE[20:], "bad.toml:2: modes: must be a list of distinct values from: cold, warm"),
        (BASE.replace("grid = 2", "grid = 99"), "bad.toml:3: targets.grid: must be an integer from 2 to 40; got 99"),
        (BASE.replace("grid = 2", "gird = 2"), "bad.toml:3: targets.gird: unknown key; valid: grid, random, csv, seed"),
        (BASE + '[[solvers]]\nname = "ga"\npopulation = [10]\n', "bad.toml:8: solvers[1].population: solver 'ga' has no such parameter"),
        (BASE + '[[solvers]]\nname = "ga"\npopulation_size = ["many"]\n', "bad.toml:8: solvers[1].population_size: solver 'ga': population_size='many' is not an integer"),
        (BASE + '[[solvers]]\nname = "ga"\nmutation_rate = [0.5, 2.0]\n', "bad.toml:8: solvers[1].mutation_rate: ga: mutation_rate must be in [0, 1], got 2.0"),
        (BASE + '[[solvers]]\nname = "gaa"\n', "bad.toml:7: solvers[1].name: 'gaa' is not a solver; valid: dls, ga, memetic"),
        (BASE + '[[solvers]]\nname = "ga"\nelite_fraction = { start = 0.1 }\n', "bad.toml:8: solvers[1].elite_fraction: a range is { start = A, stop = B, step = S }"),
        (BASE.replace('"youbot"', '"nosuchbot"'), "bad.toml:1: robots: 'nosuchbot'"),
        (BASE.replace("seeds", "x") + "seeds = [-1]\n", "bad.toml:6: solvers[0].seeds"),  # after [[solvers]]: its key
        ('seeds = [-1]\n' + BASE, "bad.toml:1: seeds: must be a list of distinct integers in [0, 2^32)"),
        (BASE + "name = [1, \n", "bad.toml:6: not valid TOML"),
        ('robots = ["youbot"]\n[[solvers]]\nname = "dls"\n', "bad.toml: targets: a [targets] table with at least one of"),
    ],
)
def test_errors_name_file_line_key_and_valid_values(text, expected):
    assert _error(text).startswith(expected), _error(text)


def test_key_lines_follow_tables_and_arrays():
    lines = key_lines(ISSUE_FORM)
    assert lines[("robots",)] == 1 and lines[("targets", "grid")] == 5
    assert lines[("solvers", 0, "mutation_rate")] == 9 and lines[("solvers", 1, "name")] == 11


def test_csv_targets_relative_to_the_study(tmp_path: Path):
    (tmp_path / "pts.csv").write_text("x,y,z\n0.2,0.0,0.3\n0.1,0.1,0.3\n", encoding="utf-8")
    (tmp_path / "s.toml").write_text('robots = ["youbot"]\n[targets]\ncsv = "pts.csv"\n[[solvers]]\nname = "dls"\n')
    study = load_study(tmp_path / "s.toml")
    (cell,) = study_cells(study)
    assert cell.target_set == "csv:pts.csv" and np.allclose(cell.points[1], [0.1, 0.1, 0.3])
    (tmp_path / "pts.csv").write_text("x,y,z\n0.2,zero,0.3\n", encoding="utf-8")
    with pytest.raises(StudyError, match=r"pts.csv:2: column .y.: .zero. is not a number"):
        load_study(tmp_path / "s.toml")


def test_a_cold_target_gets_the_same_answer_in_any_batch():
    text = BASE.replace('name = "dls"', 'name = "ga"\npopulation_size = 16\nmax_generations = 8\ntime_limit = 30.0')
    one = study_cells(parse_study(text.replace("[targets]", "batch = 8\n[targets]")))
    two = study_cells(parse_study(text.replace("[targets]", "batch = 3\n[targets]")))
    assert len(one) == 1 and len(two) == 3 and one[0].key != two[0].key
    rows = run_cell(one[0])
    split = [run_cell(c) for c in two]
    for column in ("index", "error", "iterations", "q", "stop"):
        assert rows[column] == [v for part in split for v in part[column]], column
    assert set(rows["stop"]) <= {"converged", "max_generations"}  # a budget in generations, not the clock


def test_a_study_reads_a_targets_file_as_dhkit_ik_does(tmp_path: Path):
    # one reader (dhkit.tables): a byte-order mark, a comment line and an upper-case header work in both
    from dhkit.reports.ik import read_targets_csv as ik_reader

    (tmp_path / "pts.csv").write_bytes("\ufeff# two targets\nX,Y,Z\n0.2,0.0,0.3\n0.1,0.1,0.3\n".encode())
    (tmp_path / "s.toml").write_text('robots = ["youbot"]\n[targets]\ncsv = "pts.csv"\n[[solvers]]\nname = "dls"\n')
    (cell,) = study_cells(load_study(tmp_path / "s.toml"))
    points, rpy, quaternions = ik_reader(tmp_path / "pts.csv")
    assert rpy is None and quaternions is None and np.array_equal(cell.points, points)
    (tmp_path / "pts.csv").write_text("x,y,z,roll,pitch,yaw\n0.2,0,0.3,0,0,0\n", encoding="utf-8")
    with pytest.raises(StudyError, match=r"pts.csv:1: unknown column 'roll'; the header is x,y,z \(metres\)"):
        load_study(tmp_path / "s.toml")


def test_a_study_refuses_a_target_beyond_10_km_at_its_line(tmp_path: Path):
    # the targets file's bounds check is dhkit.tables.read_targets', the one reader (dhkit ik uses it too)
    (tmp_path / "pts.csv").write_text("x,y,z\n0.2,0.0,0.3\n# far\n0.1,20000,0.3\n", encoding="utf-8")
    (tmp_path / "s.toml").write_text('robots = ["youbot"]\n[targets]\ncsv = "pts.csv"\n[[solvers]]\nname = "dls"\n')
    with pytest.raises(StudyError) as info:
        load_study(tmp_path / "s.toml")
    message = str(info.value)
    assert message.startswith(f"{tmp_path / 's.toml'}:3: targets.csv: {tmp_path / 'pts.csv'}:4: column 'y': 20000 is "
                              "outside [-10000, 10000]"), message
    assert "10 km" in message and "\n" not in message
    (tmp_path / "pts.csv").write_text("x,y,z\n0.2,0.0,0.3\n0.1,-9999,0.3\n", encoding="utf-8")
    assert len(study_cells(load_study(tmp_path / "s.toml"))[0].points) == 2  # within the bound: read


def test_an_unknown_robot_lists_the_shipped_ones_once_and_a_bad_file_says_its_line(tmp_path: Path):
    study = tmp_path / "s.toml"
    study.write_text('robots = ["nosuch"]\n[targets]\ngrid = 2\n[[solvers]]\nname = "dls"\n', encoding="utf-8")
    with pytest.raises(StudyError) as info:
        load_study(study)
    message = str(info.value)
    assert message.startswith(f"{study}:1: robots: 'nosuch' is neither a shipped robot nor a file")
    assert message.count("youbot") == 1, message
    (tmp_path / "arm.xml").write_text('<robot name="x" format="7"/>', encoding="utf-8")
    study.write_text(study.read_text(encoding="utf-8").replace("nosuch", "arm.xml"), encoding="utf-8")
    with pytest.raises(StudyError, match=r"s.toml:1: robots: 'arm.xml': .*arm.xml:1: robot.format: '7'"):
        load_study(study)
