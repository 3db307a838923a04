"""What a new user meets first: bad input is one red line with the right exit code, help says what is true."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from dhkit_cli.main import app

runner = CliRunner()


def _one_red_line(result) -> str:
    """The error output of a refused command: a single line, no traceback."""
    text = result.output.strip()
    assert "Traceback" not in text, text
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    return lines[0]


@pytest.mark.parametrize("seed", ["-1", "x", "1.5"])
def test_a_bad_sea_seed_is_one_line_not_a_traceback(seed):
    result = runner.invoke(app, ["view", "--robot", "knuckle", "--headless", "--port", "1",
                                 "--sea", f"hs=2.5,tp=9,seed={seed}"])
    line = _one_red_line(result)
    assert result.exit_code == 1 and "seed" in line and seed in line
