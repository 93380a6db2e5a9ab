"""``lira-hw keys``: a certificate authority and the robot, teacher and observer certificates it signs.

``keys init --dir DIR`` writes ``DIR/ca.crt`` and ``DIR/ca.key``; ``keys issue --dir DIR NAME --role R``
writes ``DIR/NAME.crt`` and ``DIR/NAME.key`` (ECDSA P-256, PKCS#8, the key readable by its owner only).
The common name is NAME, the name access control and ``lira-hw topics`` show; the role is the
certificate's organizational unit. A robot certificate carries the names and addresses laptops dial
(``--host``) as subject alternative names, which TLS checks on connect.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from lira_hw.command_line import add_common
from lira_hw.config import Config
from lira_hw.errors import CertificateError

ROLES = ("robot", "teacher", "observer")
CA = "ca"  # DIR/ca.crt, DIR/ca.key
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
CA_DAYS = 3650
CERT_DAYS = 825


@dataclass(frozen=True)
class Identity:
    """Who a certificate names: its common name, role and, for a robot, the hosts it may be dialled as."""

    name: str
    role: str
    hosts: tuple[str, ...] = ()


def init_ca(directory: Path) -> Path:
    """Make a certificate authority in ``directory``; refuses to replace one that is there."""
    crt, key_path = directory / f"{CA}.crt", directory / f"{CA}.key"
    if crt.exists() or key_path.exists():
        raise CertificateError(f"{crt} already exists: a new CA would void every certificate it signed")
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"lira-hw CA {directory.resolve().name}")])
    cert = (
        _builder(name, name, key.public_key(), CA_DAYS)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_usage(cert_sign=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    directory.mkdir(parents=True, exist_ok=True)
    _write(directory, CA, cert, key)
    return crt


def issue(directory: Path, name: str, role: str, hosts: tuple[str, ...] = ()) -> Path:
    """Sign a certificate for ``name`` as ``role`` with the CA in ``directory``; the path of NAME.crt."""
    if not NAME.fullmatch(name) or name == CA:
        raise CertificateError(f"name {name!r}: use letters, digits, '.', '_' or '-' (and not {CA!r})")
    if role not in ROLES:
        raise CertificateError(f"role {role!r}: must be one of {', '.join(ROLES)}")
    if role == "robot" and not hosts:
        raise CertificateError("a robot certificate needs --host: every name or address laptops dial it by")
    if role != "robot" and hosts:
        raise CertificateError("only a robot certificate names hosts (--host)")
    if (directory / f"{name}.crt").exists():
        raise CertificateError(f"{directory / name}.crt already exists")
    ca_cert, ca_key = _load_ca(directory)
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name(
        [
            x509.NameAttribute(NameOID.COMMON_NAME, name),
            x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, role),
        ]
    )
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if role == "robot":
        usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
    builder = (
        _builder(subject, ca_cert.subject, key.public_key(), CERT_DAYS)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_usage(cert_sign=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
    )
    if hosts:
        builder = builder.add_extension(x509.SubjectAlternativeName([_san(h) for h in hosts]), critical=False)
    _write(directory, name, builder.sign(ca_key, hashes.SHA256()), key)
    return directory / f"{name}.crt"


def identity(cert: x509.Certificate) -> Identity:
    """The name, role and hosts a certificate states."""
    cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    ou = cert.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        names = [*san.get_values_for_type(x509.DNSName), *san.get_values_for_type(x509.IPAddress)]
        hosts = tuple(str(h) for h in names)
    except x509.ExtensionNotFound:
        hosts = ()
    return Identity(str(cn[0].value) if cn else "", str(ou[0].value) if ou else "", hosts)


def read_certificate(path: str | Path) -> x509.Certificate:
    """The PEM certificate at ``path``; ``CertificateError`` naming the file when it is missing or not one."""
    try:
        return x509.load_pem_x509_certificate(Path(path).read_bytes())
    except OSError as exc:
        raise CertificateError(f"cannot read {path}: {exc.strerror}") from None
    except ValueError:
        raise CertificateError(f"{path} is not a PEM certificate") from None


def signed_by(cert: x509.Certificate, ca: x509.Certificate) -> bool:
    """True when ``ca`` signed ``cert``."""
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        return False
    return True


def issued(ca_path: str | Path) -> list[Identity]:
    """The certificates beside the CA at ``ca_path`` that it signed, other than its own; sorted by name."""
    ca = read_certificate(ca_path)
    found = []
    for path in sorted(Path(ca_path).parent.glob("*.crt")):
        if path.resolve() == Path(ca_path).resolve():
            continue
        try:
            cert = read_certificate(path)
        except CertificateError:
            continue
        if signed_by(cert, ca):
            found.append(identity(cert))
    return found


def _builder(
    subject: x509.Name, issuer: x509.Name, public_key: ec.EllipticCurvePublicKey, days: int
) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    return (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer)
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
    )


def _usage(*, cert_sign: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=not cert_sign,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=cert_sign,
        crl_sign=cert_sign,
        encipher_only=False,
        decipher_only=False,
    )


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _load_ca(directory: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    cert = read_certificate(directory / f"{CA}.crt")
    try:
        key = serialization.load_pem_private_key((directory / f"{CA}.key").read_bytes(), password=None)
    except OSError as exc:
        raise CertificateError(f"cannot read {directory / CA}.key: {exc.strerror}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise CertificateError(f"{directory / CA}.key is not the EC key lira-hw keys init makes")
    return cert, key


def _write(directory: Path, name: str, cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> None:
    key_pem = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    fd = os.open(directory / f"{name}.key", os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key_pem)
    (directory / f"{name}.crt").write_bytes(cert.public_bytes(serialization.Encoding.PEM))


# ---------------------------------------------------------------------------------------------
# Command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``keys init --dir DIR`` and ``keys issue --dir DIR NAME --role R [--host H ...]``."""
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    init = sub.add_parser("init", help="make a certificate authority in DIR")
    init.add_argument("--dir", type=Path, required=True, help="where ca.crt and ca.key go")
    iss = sub.add_parser("issue", help="sign a certificate for a robot, a teacher or an observer")
    iss.add_argument("--dir", type=Path, required=True, help="the CA's directory; NAME.crt/.key go there")
    iss.add_argument("name", help="the certificate's name (its common name), e.g. rosbot or alice-laptop")
    iss.add_argument("--role", choices=ROLES, required=True, help="teacher (may drive), observer (reads)")
    iss.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME_OR_IP",
        help="robot: a name or address laptops dial (repeatable)",
    )
    for p in (init, iss):
        add_common(p, "nested_")  # --config and --set after the action too


def run(args: argparse.Namespace, config: Config) -> int:
    """Make the CA or the certificate and say where it went."""
    if args.action == "init":
        crt = init_ca(args.dir)
        print(f"certificate authority {crt} (keep {args.dir / (CA + '.key')} off the robot and secret)")
        return 0
    crt = issue(args.dir, args.name, args.role, tuple(args.host))
    hosts = f" for {', '.join(args.host)}" if args.host else ""
    print(f"{args.role} certificate {crt} and key {crt.with_suffix('.key')}{hosts}")
    return 0
