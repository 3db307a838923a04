"""Capytaine RAOs (dhkit/sea/rao.py, `dhkit rao`): long waves, the heave resonance, symmetry, the shipped table.

One coarse BEM run (80 panels, 7 periods, 3 headings) serves every check; the full mesh runs only in
the shipping step (docs/reports.md) and `dhkit rao`'s timing.
"""

import math

import numpy as np
import pytest

from dhkit.sea.vessel import bem_rao, parse_rao_csv, rao_to_csv

pytest.importorskip("capytaine")

from dhkit.sea.errors import SeaStateError  # noqa: E402
from dhkit.sea.rao import HullSpec, compute_rao  # noqa: E402

PERIODS = [4.0, 6.5, 7.0, 7.5, 8.0, 12.0, 60.0]
HEADINGS = [0.0, 90.0, 180.0]
HULL = HullSpec(length=90.0, beam=20.0, draft=6.5, panel_size=8.0)


@pytest.fixture(scope="module")
def run():
    return compute_rao(HULL, periods=PERIODS, headings_deg=HEADINGS)


def test_long_waves_heave_one_and_in_phase(run):
    table = run.table
    long = int(np.argmin(table.omega))  # 60 s: the vessel rides the wave
    for h in range(len(HEADINGS)):
        heave = table.rao[h, long, 2]
        assert abs(heave) == pytest.approx(1.0, abs=0.02)
        assert math.degrees(np.angle(heave)) == pytest.approx(0.0, abs=3.0)
    # and follows the wave's slope: pitch k rad/m in head seas, bow down (+) as the crest comes aft: -90 deg
    k = table.omega[long] ** 2 / 9.81
    pitch = table.rao[2, long, 4]
    assert abs(pitch) == pytest.approx(k, rel=0.05)
    assert math.degrees(np.angle(pitch)) == pytest.approx(-90.0, abs=5.0)
    roll = table.rao[1, long, 3]  # beam seas: port side up as the slope rises to port
    assert abs(roll) == pytest.approx(k, rel=0.1)
    assert math.degrees(np.angle(roll)) == pytest.approx(-90.0, abs=5.0)


def test_heave_natural_period_matches_the_hydrostatic_estimate(run):
    # the RAO's resonance (heave lagging its force by 90 deg) against 2 pi sqrt((rho L B T + A33) / (rho g L B))
    assert 6.0 < run.heave_period < 9.0
    assert run.heave_period == pytest.approx(run.heave_estimate, rel=0.05)
    rho, g = HULL.rho, 9.81
    a33 = np.interp(2 * math.pi / run.heave_estimate, run.omega, run.added_mass[:, 2, 2])
    by_hand = 2 * math.pi * math.sqrt((rho * 90 * 20 * 6.5 + a33) / (rho * g * 90 * 20))
    assert run.heave_estimate == pytest.approx(by_hand, rel=0.01)
    assert run.stiffness[2, 2] == pytest.approx(rho * g * 90 * 20, rel=1e-6)  # Capytaine's hydrostatics


def test_head_and_following_seas_are_symmetric(run):
    table = run.table
    scale = np.abs(table.rao[:, :, 2]).max()
    for h in (0, 2):  # 0 and 180 deg: no roll, sway or yaw on a hull symmetric about its centre line
        for j in (1, 3, 5):
            assert np.abs(table.rao[h, :, j]).max() < 1e-6 * scale
    beam = table.rao[1]  # beam seas on a fore-aft symmetric box: no surge, pitch or yaw
    for j in (0, 4, 5):
        assert np.abs(beam[:, j]).max() < 1e-6 * scale


def test_roll_damping_is_what_limits_roll(run):
    low = compute_rao(HullSpec(panel_size=20.0, roll_damping=0.02), periods=[11.0, 12.0, 13.0], headings_deg=[90.0])
    high = compute_rao(HullSpec(panel_size=20.0, roll_damping=0.10), periods=[11.0, 12.0, 13.0], headings_deg=[90.0])
    assert np.abs(low.table.rao[0, :, 3]).max() > 2.2 * np.abs(high.table.rao[0, :, 3]).max()  # 5x the damping
    assert "roll damping 2 % of critical" in low.table.source


def test_table_round_trips_through_the_csv_with_its_source(run):
    text = rao_to_csv(run.table)
    assert text.startswith("# Capytaine ")
    table = parse_rao_csv(text, "bem.csv")
    assert "GM 2 m" in table.source and "80 hull panels" in table.source
    np.testing.assert_allclose(table.rao, run.table.rao, rtol=1e-4, atol=1e-9)


def test_shipped_bem_table_names_its_source():
    table = bem_rao()
    assert table.source.startswith("Capytaine 3.0")
    assert "box hull 90 m x 20 m x 6.5 m draft" in table.source and "roll damping 5 % of critical" in table.source
    long = int(np.argmin(table.omega))
    assert abs(table.rao[-1, long, 2]) == pytest.approx(1.0, abs=0.03)


def test_bad_hulls_are_named():
    with pytest.raises(SeaStateError, match="roll_damping"):
        HullSpec(roll_damping=1.5)
    with pytest.raises(SeaStateError, match="gm"):
        HullSpec(gm=-1.0)
    with pytest.raises(SeaStateError, match="headings"):
        compute_rao(HullSpec(panel_size=20.0), periods=[5.0, 8.0], headings_deg=[200.0])
    with pytest.raises(SeaStateError, match="no such mesh file"):
        compute_rao(HullSpec(mesh="/nonexistent/hull.stl"), periods=[5.0, 8.0], headings_deg=[180.0])


def _stl_box(path, length, beam, depth, top):
    """An ASCII STL of a closed box hull, its bottom at ``top - depth`` (z up, the waterline at z = 0)."""
    x, y, z = 0.5 * length, 0.5 * beam, (top - depth, top)
    corners = np.array([[sx * x, sy * y, zz] for zz in z for sy in (-1, 1) for sx in (-1, 1)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    lines = ["solid hull"]
    for a, b, c, d in quads:
        for tri in ((a, b, c), (a, c, d)):
            p = corners[list(tri)]
            n = np.cross(p[1] - p[0], p[2] - p[0])
            lines.append(f"facet normal {n[0]:g} {n[1]:g} {n[2]:g}\n outer loop")
            lines += [f"  vertex {v[0]:g} {v[1]:g} {v[2]:g}" for v in p]
            lines.append(" endloop\nendfacet")
    path.write_text("\n".join(lines + ["endsolid hull"]) + "\n")


def test_cli_writes_the_csv_sea_report_reads(tmp_path):
    import json

    from typer.testing import CliRunner

    from dhkit.sea.vessel import read_rao_csv
    from dhkit_cli.main import app

    out = tmp_path / "rao.csv"
    result = CliRunner().invoke(app, ["rao", "--hull", "box", "--length", "60", "--beam", "14", "--draft", "5",
                                      "--panel-size", "10", "--periods", "6,9,30", "--headings", "90,180",
                                      "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    table = read_rao_csv(out)
    assert table.source == figures["source"] and "box hull 60 m x 14 m x 5 m draft" in table.source
    assert table.rao.shape == (2, 3, 6)
    bad = CliRunner().invoke(app, ["rao", "--roll-damping", "1.5", "-o", str(tmp_path / "x.csv")])
    assert bad.exit_code == 1 and "roll_damping" in bad.output and "Traceback" not in bad.output
    bad = CliRunner().invoke(app, ["rao", "--periods", "3:oops", "-o", str(tmp_path / "x.csv")])
    assert bad.exit_code == 1 and "--periods" in bad.output


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # meshio probing binary STL
def test_cli_mesh_hull_from_stl(tmp_path):
    from typer.testing import CliRunner

    from dhkit.sea.vessel import read_rao_csv
    from dhkit_cli.main import app

    pytest.importorskip("meshio")
    stl = tmp_path / "hull.stl"
    _stl_box(stl, 60.0, 14.0, 8.0, 3.0)  # 3 m freeboard: the part above z = 0 is cut off
    out = tmp_path / "rao.csv"
    result = CliRunner().invoke(app, ["rao", "--mesh", str(stl), "--periods", "8,40", "--headings", "180",
                                      "--no-lid", "-o", str(out)])
    assert result.exit_code == 0, result.output
    table = read_rao_csv(out)
    assert "mesh hull.stl (immersed part; waterline 60 m x 14 m)" in table.source
    assert abs(table.rao[0, 0, 2]) == pytest.approx(1.0, abs=0.05)  # 40 s: the hull rides the wave
    bad = CliRunner().invoke(app, ["rao", "--mesh", str(tmp_path / "none.stl"), "-o", str(out)])
    assert bad.exit_code == 1 and "no such mesh file" in bad.output
