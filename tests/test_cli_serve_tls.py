"""TLS from the command line: `dhkit serve --tls-cert/--tls-key`, clients with `--tls-ca`, with a
certificate the test makes itself; the refusals a user meets (no TLS beyond loopback, plain to TLS)."""

from __future__ import annotations

import subprocess

from netutil import dhkit_cmd, free_port, make_certificate, start_cli, stop, wait_listening
from typer.testing import CliRunner

from dhkit_cli.main import app


def test_serve_and_clients_over_tls(tmp_path):
    cert, key = make_certificate(tmp_path)
    port = str(free_port())
    server = start_cli("serve", "--robot", "youbot", "--port", port, "--token", "s3cret",
                       "--tls-cert", cert, "--tls-key", key)
    try:
        wait_listening(int(port), server)
        ok = subprocess.run(
            dhkit_cmd("input", "--port", port, "--token", "s3cret", "--tls-ca", cert, "--path", "line",
                      "--duration", "0.5"),
            capture_output=True, text=True, timeout=60,
        )
        assert ok.returncode == 0, ok.stderr
        assert "driving youbot" in ok.stdout
        plain = subprocess.run(dhkit_cmd("input", "--port", port, "--token", "s3cret", "--duration", "0.5"),
                               capture_output=True, text=True, timeout=60)
        assert plain.returncode == 1 and "give --tls-ca" in plain.stderr and "Traceback" not in plain.stderr
    finally:
        out, err = stop(server)
    assert "(TLS)" in out


def test_tls_refusals_are_one_red_line(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["serve", "--robot", "youbot", "--host", "0.0.0.0", "--token", "x"])
    assert result.exit_code == 1 and "--tls-cert" in result.output and "Traceback" not in result.output
    result = runner.invoke(app, ["serve", "--robot", "youbot", "--tls-cert", str(tmp_path / "none.pem"),
                                 "--tls-key", str(tmp_path / "none.pem")])
    assert result.exit_code == 1 and "no such file" in result.output
    assert f"--tls-cert: cannot read {tmp_path / 'none.pem'}" in result.output.replace("\n", "")  # names the file
    result = runner.invoke(app, ["input", "--tls-ca", str(tmp_path / "none.pem")])
    assert result.exit_code == 1 and "--tls-ca" in result.output and "no such file" in result.output


def test_a_port_in_use_is_one_line_that_says_so_once():
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        result = CliRunner().invoke(app, ["serve", "--robot", "youbot", "--port", str(port)])
    text = result.output.replace("\n", "")
    assert result.exit_code == 1 and "Traceback" not in text, text
    assert f"cannot listen on 127.0.0.1:{port}: address already in use" in text, text
    assert "attempting to bind" not in text, text
