"""The keyed bus: which endpoints are allowed, zenoh's mutual-TLS and access-control config, and why
a connection was refused.

With ``bus.tls_ca``, ``bus.tls_cert`` and ``bus.tls_key`` set, ``tls/HOST:PORT`` endpoints use mutual
TLS. A process that listens on one (the robot) lets remote peers in by their certificate's role:
a ``teacher`` may do anything, an ``observer`` only read, anyone else nothing; processes on the same
machine keep the loopback rendezvous. The roles come from the certificates the CA signed that lie
beside ``bus.tls_ca``. A listen endpoint open to the network without TLS is refused unless
``bus.insecure``. Zenoh does not say why a TLS connection failed, so ``why_refused`` asks the endpoint
itself with Python's ``ssl``, and zenoh's own log (``lira_hw.handshake``) when the link works.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import socket
import ssl
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cryptography import x509

from lira_hw import handshake, keys
from lira_hw.errors import ConfigError

LOG = logging.getLogger(__name__)

TLS_PROTOCOLS = ("tls", "quic")
PROBE_TIMEOUT = 2.0  # [s] for the diagnosis of a refused connection
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
READ_REQUESTS = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")


def split_endpoint(endpoint: str) -> tuple[str, str, int]:
    """``"tls/192.168.1.5:7448"`` -> ``("tls", "192.168.1.5", 7448)``; ``ConfigError`` for another shape."""
    proto, sep, address = endpoint.partition("/")
    host, colon, port = address.partition("#")[0].rpartition(":")
    if not (sep and colon and port.isdigit()):
        raise ConfigError("bus", f"endpoint {endpoint!r} must look like PROTO/HOST:PORT")
    return proto, host.strip("[]"), int(port)


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses; a wildcard or any other address is not."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def keyed(bus: Mapping[str, Any]) -> bool:
    """True when the bus has a certificate authority (tls/ endpoints possible)."""
    return bool(bus["tls_ca"])


def check(bus: Mapping[str, Any], robot: str) -> None:
    """Refuse at start what would expose the bus or cannot work: ``ConfigError`` naming key and reason."""
    for name in ("tls_ca", "tls_cert", "tls_key"):
        if bus[name] and not Path(bus[name]).is_file():
            raise ConfigError(f"bus.{name}", f"no such file: {bus[name]}")
    if bool(bus["tls_cert"]) != bool(bus["tls_key"]):
        raise ConfigError("bus.tls_key", "tls_cert and tls_key go together")
    for key in ("listen", "connect"):
        for endpoint in bus[key]:
            proto, host, _ = split_endpoint(endpoint)
            if proto in TLS_PROTOCOLS and not keyed(bus):
                raise ConfigError("bus.tls_ca", f"{endpoint} in bus.{key} needs a CA (lira-hw keys init)")
            if key == "listen" and proto in TLS_PROTOCOLS and not bus["tls_cert"]:
                raise ConfigError("bus.tls_cert", f"listening on {endpoint} needs this machine's certificate")
            if key == "listen" and proto not in TLS_PROTOCOLS and not is_loopback(host):
                exposed = (
                    f"{endpoint} lets anyone who reaches this machine read every sensor of robot "
                    f"{robot!r} and drive its base"
                )
                if not bus["insecure"]:
                    raise ConfigError(
                        "bus.listen",
                        f"{exposed}; listen on tls/HOST:PORT with bus.tls_* keys (lira-hw keys), "
                        "or set bus.insecure = true",
                    )
                LOG.warning("bus.insecure: %s", exposed)


def may_command(bus: Mapping[str, Any]) -> None:
    """``ConfigError`` when this machine dials the robot with an observer's certificate: the robot would
    drop its commands without a word (zenoh's access control gives the sender no feedback)."""
    if not (bus["connect"] and bus["tls_cert"]):
        return
    who = keys.identity(keys.read_certificate(bus["tls_cert"]))
    if who.role == "observer":
        raise ConfigError(
            "bus.tls_cert",
            f"{who.name!r} is an observer's certificate: the robot reads its commands as nothing and drops "
            "them; command with a teacher's certificate (lira-hw keys issue ... --role teacher)",
        )


def insert(zc: Any, bus: Mapping[str, Any], listen: list[str]) -> None:
    """Add mutual TLS (and, when listening on TLS, the access control by role) to zenoh config ``zc``."""
    if not keyed(bus):
        return
    tls = {"root_ca_certificate": bus["tls_ca"], "enable_mtls": bool(bus["tls_cert"])}
    if bus["tls_cert"]:
        tls |= {"connect_certificate": bus["tls_cert"], "connect_private_key": bus["tls_key"]}
        tls |= {"listen_certificate": bus["tls_cert"], "listen_private_key": bus["tls_key"]}
    zc.insert_json5("transport/link/protocols", json.dumps(["tcp", "tls"]))
    for name, value in tls.items():
        zc.insert_json5(f"transport/link/tls/{name}", json.dumps(value))
    if any(split_endpoint(e)[0] in TLS_PROTOCOLS for e in listen):
        zc.insert_json5("access_control", json.dumps(access_control(keys.issued(bus["tls_ca"]))))


def access_control(identities: list[keys.Identity]) -> dict[str, Any]:
    """Zenoh's ACL: loopback tcp and teachers may do anything, observers only read, others nothing."""
    teachers = [i.name for i in identities if i.role == "teacher"]
    observers = [i.name for i in identities if i.role == "observer"]
    LOG.info("keyed bus: teachers %s; observers %s", teachers or "none", observers or "none")
    if not teachers + observers:
        LOG.warning("keyed bus: no teacher or observer certificate beside the CA: no remote peer may use it")
    subjects = [{"id": "local", "interfaces": ["lo"], "link_protocols": ["tcp"]}]
    policies = [{"rules": ["all_in", "all_out"], "subjects": ["local"]}]
    if teachers:
        subjects.append({"id": "teacher", "link_protocols": ["tls"], "cert_common_names": teachers})
        policies.append({"rules": ["all_in", "all_out"], "subjects": ["teacher"]})
    if observers:
        subjects.append({"id": "observer", "link_protocols": ["tls"], "cert_common_names": observers})
        policies.append({"rules": ["read_in", "all_out"], "subjects": ["observer"]})
    rules = [
        {"id": rule, "permission": "allow", "flows": [flow], "messages": list(msgs), "key_exprs": ["lira/**"]}
        for rule, flow, msgs in (
            ("all_in", "ingress", MESSAGES),
            ("all_out", "egress", MESSAGES),
            ("read_in", "ingress", READ_REQUESTS),
        )
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


# ---------------------------------------------------------------------------------------------
# Why a connection was refused


def why_refused(endpoint: str, bus: Mapping[str, Any]) -> str:
    """The likely reason zenoh could not connect to ``endpoint``, found by probing it."""
    proto, host, port = split_endpoint(endpoint)
    try:
        socket.create_connection((host, port), timeout=PROBE_TIMEOUT).close()
    except ConnectionRefusedError:
        return f"nothing listens on {host}:{port} (is the robot's driver node running? is the port right?)"
    except OSError as exc:
        return f"{host}:{port} cannot be reached ({exc.strerror or exc}): wrong address, or a firewall"
    if proto not in TLS_PROTOCOLS:
        if _peer_certificate(host, port) is not None:
            return (
                f"{host}:{port} is a keyed (TLS) endpoint: connect to tls/{host}:{port} with "
                "bus.tls_ca, bus.tls_cert and bus.tls_key (lira-hw keys)"
            )
        return f"{host}:{port} accepts connections, but {handshake.why(bus, endpoint)}"
    return _tls_reason(host, port, bus) or f"TLS with {host}:{port} works, but {handshake.why(bus, endpoint)}"


def _tls_reason(host: str, port: int, bus: Mapping[str, Any]) -> str | None:
    """Why TLS with the endpoint fails, or None when it works."""
    context = ssl.create_default_context(cafile=bus["tls_ca"])
    context.minimum_version = ssl.TLSVersion.TLSv1_3
    if bus["tls_cert"]:
        context.load_cert_chain(bus["tls_cert"], bus["tls_key"])
    try:
        with (
            socket.create_connection((host, port), timeout=PROBE_TIMEOUT) as raw,
            context.wrap_socket(raw, server_hostname=host) as tls,
        ):
            tls.settimeout(PROBE_TIMEOUT)
            tls.recv(1)  # TLS 1.3 reports a rejected client certificate only after the handshake
    except ssl.SSLCertVerificationError as exc:
        if "mismatch" in str(exc.verify_message):
            der = _peer_certificate(host, port)
            names = ", ".join(keys.identity(x509.load_der_x509_certificate(der)).hosts) if der else "none"
            return (
                f"the robot's certificate does not name {host} (it names: {names}): dial one of those, or "
                f"issue the robot a certificate with --host {host}"
            )
        return (
            f"the robot's certificate is not signed by bus.tls_ca ({bus['tls_ca']}): its keys and yours "
            f"come from different certificate authorities ({exc.verify_message})"
        )
    except ssl.SSLError as exc:
        text = str(exc).lower()
        if "certificate required" in text:
            return "the robot requires a client certificate and this process has none (bus.tls_cert)"
        if "unknown ca" in text or "bad certificate" in text or "decrypt" in text:
            return (
                f"the robot does not accept the certificate {bus['tls_cert']}: it was issued by another "
                "certificate authority than the robot's"
            )
        return f"TLS with {host}:{port} failed: {exc}"
    except TimeoutError:
        pass  # the handshake went through and the robot waits for zenoh: TLS is not the problem
    except OSError as exc:
        return f"{host}:{port} closed the connection during TLS ({exc})"
    return None


def _peer_certificate(host: str, port: int) -> bytes | None:
    """The certificate (DER) the TLS endpoint presents, unverified; None if it does not speak TLS."""
    context = ssl.create_default_context()
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE
    try:
        with (
            socket.create_connection((host, port), timeout=PROBE_TIMEOUT) as raw,
            context.wrap_socket(raw, server_hostname=host) as tls,
        ):
            return tls.getpeercert(binary_form=True)
    except (OSError, ssl.SSLError):
        return None
