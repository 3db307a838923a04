"""Rough edges a new user met (issue 15's follow-up): each is one clear line now."""

from __future__ import annotations

import math

import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import make_solver


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0, -1e-3])
def test_a_tolerance_must_be_finite_and_positive(bad):
    with pytest.raises(InvalidParameterError, match="tolerance must be a finite number > 0 m"):
        make_solver("dls", dhkit.load_robot("youbot"), tolerance=bad)


def test_importing_a_dhkit_robot_file_as_urdf_says_what_it_is(tmp_path):
    from importlib import resources

    from dhkit.model.urdf_import import URDFImportError, import_urdf

    path = tmp_path / "youbot.xml"
    path.write_bytes(resources.files("dhkit.robots").joinpath("youbot.xml").read_bytes())
    with pytest.raises(URDFImportError) as exc:
        import_urdf(path, base="base", tip="tip")
    assert "not a URDF (this is a dhkit robot file" in str(exc.value) and str(path) in str(exc.value)
