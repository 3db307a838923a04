"""dhkit plc refuses a wrong mapping or an unsafe connection with one line and exit 1, before anything moves."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from dhkit_cli.main import app
from tests.netutil import free_port, stop
from tests.plcutil import SimProcess, rsa_certificate

pytest.importorskip("asyncua")


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    s = SimProcess(tmp_path_factory.mktemp("plc-checks")).start()
    yield s
    stop(s.proc)


def _plc(endpoint: str, map_file, *extra: str):
    # no server listens on this port: a bridge that got past the PLC's checks fails there, after them
    args = ["plc", "--robot", "knuckle", "--endpoint", endpoint, "--map", str(map_file), "--port", str(free_port()),
            *extra]
    return CliRunner().invoke(app, args)


def _one_line(result) -> str:
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, result.output
    return lines[0]


def _edited(sim, tmp_path, old: str, new: str):
    text = sim.map.read_text()
    assert old in text
    path = tmp_path / "plc.toml"
    path.write_text(text.replace(old, new))
    return path


def test_the_simulators_own_map_passes_every_check_on_the_plc(sim):
    line = _one_line(_plc(sim.endpoint, sim.map))
    assert "is `dhkit serve` running?" in line  # the PLC's nodes were all fine; the server is not there
    last = sim.writes()[-1]
    assert last["values"]["Bridge.Enable"] is False  # the bridge left the PLC disabled, holding


def test_a_node_may_be_named_by_its_browse_path(sim, tmp_path):
    ns = sim.map.read_text().split('"ns=')[1].split(";")[0]
    node = f'"ns={ns};s=Crane.slew.Setpoint"'
    path = _edited(sim, tmp_path, node, f'"/0:Objects/{ns}:Crane/{ns}:slew/{ns}:Setpoint"')
    assert "is `dhkit serve` running?" in _one_line(_plc(sim.endpoint, path))
    path = _edited(sim, tmp_path, node, f'"/0:Objects/{ns}:Crane/{ns}:slew/{ns}:Setpiont"')
    line = _one_line(_plc(sim.endpoint, path))
    assert "joints.slew.setpoint" in line and "Setpiont" in line and "does not exist" in line


def test_an_unknown_node_is_named_with_its_field_and_line(sim, tmp_path):
    path = _edited(sim, tmp_path, "Crane.knuckle.Actual\"", "Crane.knuckle.Actaul\"")
    line = _one_line(_plc(sim.endpoint, path))
    assert "plc.toml:" in line and "joints.knuckle.actual" in line and "Crane.knuckle.Actaul" in line
    assert "does not exist" in line


def test_a_node_of_the_wrong_data_type_is_refused(sim, tmp_path):
    path = _edited(sim, tmp_path, "Crane.slew.Setpoint\"", "Crane.PLC.Fault\"")
    line = _one_line(_plc(sim.endpoint, path))
    assert "joints.slew.setpoint" in line and "Crane.PLC.Fault" in line and "Boolean" in line


def test_a_read_only_node_where_the_bridge_writes_is_refused(sim, tmp_path):
    path = _edited(sim, tmp_path, "Crane.rope.Setpoint\"", "Crane.rope.Actual\"")
    line = _one_line(_plc(sim.endpoint, path))
    assert "joints.rope.setpoint" in line and "not writable" in line


def test_a_joint_without_nodes_and_a_bad_unit_are_refused_before_connecting(sim, tmp_path):
    text = sim.map.read_text()
    start = text.index("[joints.rope]")
    path = tmp_path / "plc.toml"
    path.write_text(text[:start])
    before = len(sim.writes())
    line = _one_line(_plc(sim.endpoint, path))
    assert "joints.rope" in line and "has no nodes" in line
    path.write_text(text.replace('unit = "mm"', 'unit = "deg"', 1))
    line = _one_line(_plc(sim.endpoint, path))
    assert "joints.telescope.unit" in line and "prismatic" in line
    assert len(sim.writes()) == before  # nothing reached the PLC


def test_security_none_off_this_machine_is_refused_unless_insecure(sim, tmp_path):
    from dhkit.plc.nodes import Security, check_insecure

    line = _one_line(_plc("opc.tcp://192.0.2.10:4840", sim.map))
    assert "security policy None" in line and "--insecure" in line
    warning = check_insecure("opc.tcp://192.0.2.10:4840", Security(), True)
    assert warning.startswith("INSECURE")
    assert check_insecure("opc.tcp://127.0.0.1:4840", Security(), False) is None


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    """A simulator offering only Basic256Sha256, trusting one client certificate, with a user and password."""
    folder = tmp_path_factory.mktemp("plc-secure")
    server_cert, server_key = rsa_certificate(folder, "plc", "urn:dhkit:plc-sim")
    client_cert, client_key = rsa_certificate(folder, "bridge", "urn:dhkit:plc-bridge")
    other_cert, other_key = rsa_certificate(folder, "intruder", "urn:dhkit:plc-bridge")
    s = SimProcess(folder, "--security", "Basic256Sha256", "--cert", server_cert, "--key", server_key,
                   "--trust", client_cert, "--user", "operator", "--password", "s3cret").start()
    yield s, {"server": server_cert, "client": (client_cert, client_key), "other": (other_cert, other_key)}
    stop(s.proc)


@pytest.mark.parametrize("mode", ["SignAndEncrypt", "Sign"])
def test_basic256sha256_with_the_trusted_certificate_and_password_gets_through(secure, mode):
    s, certs = secure
    cert, key = certs["client"]
    line = _one_line(_plc(s.endpoint, s.map, "--security", "Basic256Sha256", "--mode", mode, "--cert", cert,
                          "--key", key, "--peer-cert", certs["server"], "--user", "operator", "--password", "s3cret"))
    assert "is `dhkit serve` running?" in line  # past the PLC's security and node checks


@pytest.mark.parametrize("case, says", [
    ("untrusted certificate", "BadCertificateUntrusted"),
    ("not the PLC's certificate", "is not --peer-cert"),
    ("wrong password", "BadUserAccessDenied"),
    ("policy None", "No matching endpoints"),
])
def test_a_wrong_certificate_password_or_policy_is_one_line(secure, case, says):
    s, certs = secure
    cert, key = certs["other" if case == "untrusted certificate" else "client"]
    password = "guess" if case == "wrong password" else "s3cret"
    security = [] if case == "policy None" else ["--security", "Basic256Sha256", "--cert", cert, "--key", key]
    if case == "not the PLC's certificate":  # the bridge expects another PLC: a man in the middle, say
        security += ["--peer-cert", certs["other"][0]]
    before = len(s.writes())
    line = _one_line(_plc(s.endpoint, s.map, *security, "--user", "operator", "--password", password))
    assert "refused" in line or "did not answer" in line, line
    assert says in line
    assert "is `dhkit serve` running?" not in line
    assert len(s.writes()) == before
