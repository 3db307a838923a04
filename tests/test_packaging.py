"""A non-editable install works from any directory: robots travel inside, no generic top-level `cli`."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "-w", str(out), str(ROOT)], check=True, cwd=out)
    return next(out.glob("dhkit-*.whl"))


def test_wheel_contents(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    for robot in ("knuckle", "scara", "youbot"):
        assert f"dhkit/robots/{robot}.xml" in names
    assert "dhkit_cli/main.py" in names
    assert not any(n.startswith("cli/") for n in names), "a generic top-level 'cli' package would be installed"
    tops = {n.split("/")[0] for n in names if not n.startswith("dhkit-")}
    assert tops == {"dhkit", "dhkit_cli"}
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "dhkit = dhkit_cli.main:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_installed_wheel_runs_from_another_directory(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                    str(wheel)], check=True)
    code = ("import dhkit, dhkit_cli.main as m; r = dhkit.load_robot('knuckle'); "
            "print(dhkit.__file__); print(round(float(r.position([0, 0, 0, 0])[0]), 3))")
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         check=True).stdout
    assert out.splitlines()[0].startswith(str(target))
    assert "33.5" in out


def test_licence_is_an_spdx_expression(wheel):
    """setuptools deprecates `license = { text = ... }`; the SPDX string becomes License-Expression."""
    meta = next(n for n in zipfile.ZipFile(wheel).namelist() if n.endswith("METADATA"))
    text = zipfile.ZipFile(wheel).read(meta).decode()
    assert "License-Expression: MIT" in text
    assert 'license = "MIT"' in (ROOT / "pyproject.toml").read_text()
