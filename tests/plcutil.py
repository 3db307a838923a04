"""Helpers of the PLC tests: a plc-sim process, its write log, RSA certificates for OPC UA."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from tests.netutil import free_port, start_cli


class SimProcess:
    """``dhkit plc-sim`` as a process on a free port; ``map`` is the node map it writes, ``log`` its writes."""

    def __init__(self, folder: Path, *extra: str, robot: str = "knuckle", port: int | None = None, name: str = "sim",
                 timeout: float | None = None):
        self.folder, self.robot, self.extra = Path(folder), robot, extra
        # a busy machine may stall a process for half a second: the tests of faults give both sides' dead
        # men a second, so that only the faults they make are faults
        self.timeout = timeout
        self.port = port or free_port()
        self.endpoint = f"opc.tcp://127.0.0.1:{self.port}"
        self.map = self.folder / f"{name}.toml"
        self.log = self.folder / f"{name}.jsonl"
        self.proc = None

    def start(self, wait: float = 60.0) -> SimProcess:
        self.map.unlink(missing_ok=True)
        watchdog = () if self.timeout is None else ("--watchdog", str(self.timeout))
        self.proc = start_cli("plc-sim", "--robot", self.robot, "--endpoint", self.endpoint, "--map-out", str(self.map),
                              "--log", str(self.log), *watchdog, *self.extra)
        deadline = time.monotonic() + wait
        while not self.map.exists():  # written once the server listens
            assert self.proc.poll() is None, self.proc.communicate()
            assert time.monotonic() < deadline, "plc-sim did not start"
            time.sleep(0.1)
        time.sleep(0.2)  # written in one go, but not atomically
        if self.timeout is not None:
            text = self.map.read_text()
            self.map.write_text(text.replace("heartbeat_timeout = 0.5", f"heartbeat_timeout = {self.timeout}"))
        return self

    def records(self) -> list[dict]:
        if not self.log.exists():
            return []
        out = []
        for line in self.log.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # the line being written
                pass
        return out

    def writes(self, since: float = -math.inf) -> list[dict]:
        return [r for r in self.records() if r["kind"] == "write" and r["t"] > since]

    def event_time(self, event: str) -> float:
        return [r["t"] for r in self.records() if r["kind"] == "event" and r["event"] == event][-1]


def is_hold(write: dict, tolerance: float = 1e-6, *, slack: dict | None = None) -> bool:
    """A write whose setpoints are the actual position it was received at, velocities zero; ``slack`` (PLC
    units by joint) allows for the motion the PLC made since the bridge last read it."""
    values, actual = write["values"], write["actual"]
    for joint, now in actual.items():
        allowed = tolerance * max(1.0, abs(now)) + (slack or {}).get(joint, 0.0)
        if abs(values[f"{joint}.Setpoint"] - now) > allowed:
            return False
        if abs(values.get(f"{joint}.VelocitySetpoint", 0.0)) > 0:
            return False
    return True


def is_recent_hold(write: dict, earlier: list[dict], window: float, tolerance: float = 1e-6) -> bool:
    """A hold (velocities zero) at a position the crane occupied in the last ``window`` seconds: each setpoint
    within the range of the actual values the PLC logged with its writes since then. The bridge holds at the
    last actual it read; on a busy machine that reading is a few ticks old and the crane has moved on, but
    never from further back than its dead man (the heartbeat timeout), and never somewhere it has not been."""
    values, t = write["values"], write["t"]
    recent = [w["actual"] for w in earlier if t - window <= w["t"] <= t] + [write["actual"]]
    for joint in write["actual"]:
        seen = [a[joint] for a in recent if joint in a]
        low, high = min(seen), max(seen)
        allowed = tolerance * max(1.0, abs(low), abs(high))
        if not low - allowed <= values[f"{joint}.Setpoint"] <= high + allowed:
            return False
        if abs(values.get(f"{joint}.VelocitySetpoint", 0.0)) > 0:
            return False
    return True


def rsa_certificate(directory, name: str, uri: str) -> tuple[str, str]:
    """An RSA 2048 self-signed OPC UA application certificate (DER) and its key (PEM), as files."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (
        x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.SubjectAlternativeName([x509.UniformResourceIdentifier(uri),
                                                    x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
                                                    x509.DNSName("localhost")]), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=True, key_encipherment=True,
                                     data_encipherment=True, key_agreement=False, key_cert_sign=False,
                                     crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                       critical=False)
        .sign(key, hashes.SHA256())
    )
    directory = Path(directory)
    cert_path, key_path = directory / f"{name}.der", directory / f"{name}-key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.DER))
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.TraditionalOpenSSL,
                                           serialization.NoEncryption()))
    return str(cert_path), str(key_path)
