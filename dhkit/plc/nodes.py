"""The asyncua side of the bridge: security settings, connecting, and checking every mapped node on the PLC.

Everything that touches asyncua's client lives here, so the bridge's rules (bridge.py) read without it.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

from dhkit.errors import MissingDependencyError
from dhkit.plc.mapping import PlcError, PlcMap, PlcMapError

log = logging.getLogger(__name__)

POLICIES = ("None", "Basic256Sha256")
MODES = ("Sign", "SignAndEncrypt")


def asyncua():
    """The asyncua package, or an error naming the extra that installs it."""
    try:
        import asyncua as mod
    except ImportError:
        raise MissingDependencyError(
            "the PLC bridge and simulator need asyncua: pip install 'dhkit[plc]'"
        ) from None
    for name in ("asyncua", "asyncua.client.ua_client", "asyncua.server", "asyncua.uaprotocol"):
        logging.getLogger(name).setLevel(logging.CRITICAL)  # its own tracebacks would drown our one line
    return mod


@dataclass(frozen=True)
class Security:
    """How to talk to the PLC: ``policy`` None or Basic256Sha256, ``mode`` Sign or SignAndEncrypt;
    this side's ``cert``/``key`` (PEM or DER), the peer's certificate ``peer_cert`` to trust, and a user."""

    policy: str = "None"
    mode: str = "SignAndEncrypt"
    cert: str | None = None
    key: str | None = None
    peer_cert: str | None = None
    user: str | None = None
    password: str | None = None

    def check(self, who: str) -> Security:
        if self.policy not in POLICIES:
            raise PlcError(f"--security '{self.policy}' is not one of {', '.join(POLICIES)}")
        if self.mode not in MODES:
            raise PlcError(f"--mode '{self.mode}' is not one of {', '.join(MODES)}")
        if self.policy != "None":
            if not (self.cert and self.key):
                raise PlcError(f"--security {self.policy} needs --cert and --key ({who}'s certificate and key)")
            for option, path in (("--cert", self.cert), ("--key", self.key), ("--peer-cert", self.peer_cert)):
                if path is not None and not Path(path).is_file():
                    raise PlcError(f"{option}: cannot read {path}: no such file")
        if (self.user is None) != (self.password is None):
            raise PlcError("--user and --password go together")
        return self


def is_loopback(endpoint: str) -> bool:
    """Whether ``opc.tcp://HOST:PORT`` names this machine (127.0.0.0/8, ::1 or localhost)."""
    from dhkit.net.config import is_loopback as host_is_loopback

    return host_is_loopback(urlparse(endpoint).hostname or "")


def check_endpoint(endpoint: str) -> tuple[str, int]:
    url = urlparse(endpoint)
    if url.scheme != "opc.tcp" or not url.hostname:
        raise PlcError(f"--endpoint '{endpoint}' is not an OPC UA address such as opc.tcp://192.168.0.10:4840")
    try:
        port = url.port or 4840
    except ValueError:
        raise PlcError(f"--endpoint '{endpoint}': the port is not a number in 1..65535") from None
    return url.hostname, port


def check_insecure(endpoint: str, security: Security, insecure: bool) -> str | None:
    """Security policy None is refused off loopback unless ``insecure``; returns the warning to say."""
    if security.policy != "None":
        return None
    if is_loopback(endpoint):
        return None
    if not insecure:
        raise PlcError(
            f"security policy None to {endpoint} (not this machine) would send setpoints and passwords in clear: "
            "use --security Basic256Sha256 with --cert/--key, or --insecure to accept it"
        )
    return f"INSECURE: security policy None to {endpoint}: anyone on the network can read and write the crane's nodes"


async def connect(endpoint: str, security: Security, *, timeout: float = 4.0):
    """A connected asyncua ``Client``; a refusal (certificate, user, policy, nobody there) is one PlcError line."""
    ua_mod = asyncua()
    from asyncua import ua
    from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

    client = ua_mod.Client(endpoint, timeout=timeout)
    client.application_uri = "urn:dhkit:plc-bridge"
    if security.user is not None:
        client.set_user(security.user)
        client.set_password(security.password)
    if security.policy == "Basic256Sha256":
        if security.peer_cert:
            await _check_peer(endpoint, security, timeout)
        await client.set_security(
            SecurityPolicyBasic256Sha256,
            certificate=security.cert,
            private_key=security.key,
            server_certificate=security.peer_cert,
            mode=getattr(ua.MessageSecurityMode, security.mode),
        )
    try:
        await asyncio.wait_for(client.connect(), timeout + 1.0)
    except asyncio.TimeoutError:
        await _drop(client)
        raise PlcError(f"the PLC at {endpoint} did not answer within {timeout:g} s") from None
    except (OSError, ConnectionError) as exc:
        await _drop(client)
        raise PlcError(f"cannot connect to the PLC at {endpoint}: {exc.strerror or exc}") from None
    except Exception as exc:  # asyncua's UaError, BadSecurityChecksFailed, BadUserAccessDenied, ...
        await _drop(client)
        raise PlcError(f"the PLC at {endpoint} refused the connection: {_describe(exc, security)}") from None
    return client


def der(path: str) -> bytes:
    data = Path(path).read_bytes()
    if b"-----BEGIN" in data:
        from cryptography import x509
        from cryptography.hazmat.primitives.serialization import Encoding

        data = x509.load_pem_x509_certificate(data).public_bytes(Encoding.DER)
    return data


async def _check_peer(endpoint: str, security: Security, timeout: float) -> None:
    """The PLC must present --peer-cert's certificate; otherwise refuse before any secure message goes out."""
    import hashlib

    from asyncua import Client, ua
    from asyncua.client.client import _first_cert_from_chain

    probe = Client(endpoint, timeout=timeout)
    try:
        endpoints = await asyncio.wait_for(probe.connect_and_get_server_endpoints(), timeout + 1.0)
    except (asyncio.TimeoutError, OSError, ConnectionError) as exc:
        raise PlcError(f"cannot connect to the PLC at {endpoint}: {exc or 'timed out'}") from None
    except Exception as exc:
        raise PlcError(f"the PLC at {endpoint} refused to list its endpoints: {_describe(exc, security)}") from None
    mode = getattr(ua.MessageSecurityMode, security.mode)
    offered = [e for e in endpoints if e.SecurityPolicyUri.endswith("#Basic256Sha256") and e.SecurityMode == mode]
    if not offered:
        raise PlcError(f"the PLC at {endpoint} refused the connection: it offers no Basic256Sha256 {security.mode} "
                       "endpoint")
    theirs = _first_cert_from_chain(offered[0].ServerCertificate)
    ours = der(security.peer_cert)
    if theirs != ours:
        raise PlcError(
            f"refused the PLC at {endpoint}: its certificate (SHA-1 {hashlib.sha1(theirs).hexdigest()[:16]}) is not "
            f"--peer-cert {security.peer_cert} (SHA-1 {hashlib.sha1(ours).hexdigest()[:16]}); "
            "another machine may be answering in its place"
        )


def _describe(exc: Exception, security: Security) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if "certificate" in text.lower() or "Security" in type(exc).__name__ or "SecurityChecks" in text:
        text += " (check --cert/--key and that the PLC trusts this certificate; --peer-cert is the PLC's)"
    if "UserAccessDenied" in text or "IdentityToken" in text:
        text += " (check --user/--password)"
    if security.policy == "None" and "endpoint" in text.lower():
        text += " (the PLC may not offer security policy None: give --security Basic256Sha256)"
    return text


async def _drop(client) -> None:
    try:
        await asyncio.wait_for(client.disconnect(), 1.0)
    except Exception:  # a half-open connection has nothing left to close cleanly
        pass


async def disconnect(client) -> None:
    await _drop(client)


NUMERIC = {"Double", "Float", "Int16", "Int32", "Int64", "UInt16", "UInt32", "UInt64", "Byte", "SByte"}
INTEGER = NUMERIC - {"Double", "Float"}


@dataclass(frozen=True)
class Resolved:
    """A mapped node found on the PLC: its asyncua ``Node`` and ``VariantType``."""

    field: str
    ref: str
    node: object
    variant: object


async def _find(client, ref: str):
    from asyncua import ua

    if ref.startswith("/"):
        parts = [p for p in ref.split("/") if p]
        return await client.nodes.root.get_child(parts)
    return client.get_node(ua.NodeId.from_string(ref))


async def resolve(client, plc_map: PlcMap) -> dict[str, Resolved]:
    """Find and check every node of ``plc_map`` on the PLC: it exists, has a fitting data type and, for
    the nodes the bridge writes, is writable. The first problem is a :class:`PlcMapError` naming both."""
    from asyncua import ua

    found: dict[str, Resolved] = {}
    for field, ref, kind in plc_map.fields():
        where = plc_map.where(field, ref)
        try:
            node = await _find(client, ref)
            variant = await node.read_data_type_as_variant_type()
        except ua.UaStatusCodeError as exc:
            raise PlcMapError(f"{where}: node {ref} does not exist on the PLC ({type(exc).__name__})") from None
        except ValueError as exc:  # a malformed NodeId string
            raise PlcMapError(f"{where}: '{ref}' is not a node id or browse path ({exc})") from None
        except Exception as exc:  # a browse path with a missing step
            raise PlcMapError(f"{where}: node {ref} does not exist on the PLC ({' '.join(str(exc).split())})") from None
        name = variant.name
        want = kind.split()[0]
        ok = (name == "Boolean") if want == "bool" else (name in INTEGER if want == "counter" else name in NUMERIC)
        if not ok:
            valid = {"bool": "Boolean", "counter": "an integer type (UInt32, Int32, ...)",
                     "number": "a number (Double, Float, Int32, ...)"}[want]
            raise PlcMapError(f"{where}: node {ref} holds {name}; this field needs {valid}")
        if kind.endswith(" w"):
            access = await node.read_attribute(ua.AttributeIds.UserAccessLevel)
            if not (access.Value.Value & ua.AccessLevel.CurrentWrite.mask):
                raise PlcMapError(f"{where}: node {ref} is not writable for this user; the bridge writes it")
        found[field] = Resolved(field, ref, node, variant)
    return found
