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


def _help(*args: str) -> str:
    result = runner.invoke(app, [*args, "--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    return " ".join(result.output.replace("│", " ").split())  # rich's box borders out: phrases rejoin


def test_help_names_every_solver_and_does_not_list_three_robots_of_eleven():
    for command in ("ik", "grid-report"):
        text = _help(command)
        assert "placo-best" in text and "memetic (the default)" in text, command
    for command in ("show", "fk", "urdf", "ik"):
        assert "(knuckle, scara, youbot)" not in _help(command), command  # eleven are shipped
        assert "dhkit robots" in _help(command), command


def test_ik_help_gives_the_exit_codes_the_cli_uses():
    text = _help("ik")
    assert "exit code 2: a usage mistake" in text and "a usage or input error" not in text
    unknown = runner.invoke(app, ["ik", "youbot", "--bogus"])
    assert unknown.exit_code == 2


def test_every_command_summary_is_one_sentence_in_the_command_list():
    # a summary that wraps mid-phrase in the source shows up broken in `dhkit --help`
    for command in app.registered_commands:
        name = command.name or command.callback.__name__
        doc = (command.callback.__doc__ or "").strip()
        first = doc.split("\n\n")[0]
        assert "\n" not in first, f"{name}: the summary spans lines: {first!r}"


@pytest.mark.parametrize("args", [["sweep", "examples/studies/quickstart.toml", "--workers", "0"],
                                  ["grid-report", "--robot", "youbot", "--jobs", "0"],
                                  ["bench", "--quick", "--jobs", "0"]])
def test_a_count_below_one_is_a_bad_value_everywhere(args):
    # exit 1 (bad value) for every command, not 2 (usage) for one and 1 for the others
    result = runner.invoke(app, args)
    line = _one_red_line(result)
    assert result.exit_code == 1 and "must be >= 1; got 0" in line, line
