"""Every script in examples/ runs to completion (so the examples cannot rot)."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))
HANG_GUARD = 600  # [s] a hung example fails instead of blocking the suite; not a speed test (the quickstart
# study took 296 s on a 2-core machine with a load of 30, its whole budget was 120 s)


def test_examples_exist():
    assert any(p.name == "custom_solver.py" for p in EXAMPLES)


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script: Path, tmp_path: Path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("DISPLAY", None)
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=HANG_GUARD)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout}\n{proc.stderr}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"


# ---- studies (dhkit sweep) ----------------------------------------------------------------------------
STUDIES = sorted((Path(__file__).resolve().parents[1] / "examples" / "studies").glob("*.toml"))


def test_studies_exist():
    assert {"ga_parameters.toml", "ga_parameters_quick.toml", "quickstart.toml"} <= {p.name for p in STUDIES}


@pytest.mark.parametrize("study", STUDIES, ids=[p.name for p in STUDIES])
def test_every_study_parses_and_its_first_cell_runs(study: Path):
    from dhkit.sweeps.cells import study_cells
    from dhkit.sweeps.runner import run_cell
    from dhkit.sweeps.study import load_study

    loaded = load_study(study)
    cells = study_cells(loaded)
    assert cells and len({c.key for c in cells}) == len(cells)
    # the whole of ga_parameters takes hours: four targets of its first cell prove it runs
    first = replace(cells[0], indices=cells[0].indices[:4], points=cells[0].points[:4])
    rows = run_cell(first)
    assert len(rows["key"]) == 4 and set(rows["stop"]) <= {"converged", "max_generations", "max_iterations"}


@pytest.mark.slow
def test_the_quickstart_study_runs_from_the_cli(tmp_path: Path):
    import json

    study = next(p for p in STUDIES if p.name == "quickstart.toml")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "dhkit_cli.main", "sweep", str(study), "--out", str(tmp_path),
                           "--workers", "1", "--json"], env=env, capture_output=True, text=True, timeout=HANG_GUARD)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["cells"] == result["computed"] == 2 * 5 * 2 and result["failed"] == 0
    assert (tmp_path / "report.html").is_file() and (tmp_path / "heatmap_population_size.png").is_file()
