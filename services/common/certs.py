"""The link's certificates: a project CA and the certificates it issues, one per role.

The routers' access control names roles by certificate common name (docs/architecture.md §6.2),
so a certificate's common name IS its role (``air``, ``ground``, ``operator``,
``viewer``); the name given at issue is the file name and the organisational unit, so
``show`` tells two ground stations apart. Keys are ECDSA P-256 (what rustls, under
Zenoh's TLS, accepts and what costs least on a companion computer).

A directory holds ``ca.pem`` / ``ca.key`` and ``<name>.pem`` / ``<name>.key`` per
certificate. Private keys are written 0600 and never replaced unless ``force``.
"""

from __future__ import annotations

import contextlib
import datetime as dt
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

#: Roles a certificate can carry (its common name); see ``schemas.link.LINK_ROLES``.
ROLES = ("air", "ground", "operator", "viewer")
CA_NAME = "ca"
ORGANISATION = "helipad"
#: Names every certificate is valid for besides ``hosts``: a router on this machine.
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
CA_DAYS = 3650
DEFAULT_DAYS = 365

_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}")


class CertError(ValueError):
    """Bad input to a certificate operation (missing directory, corrupt file, ...)."""


@dataclass(frozen=True)
class CertFiles:
    """Where one certificate and its key are."""

    cert: Path
    key: Path


@dataclass(frozen=True)
class CertInfo:
    """What ``show`` reports about one certificate."""

    name: str
    subject: str
    role: str | None
    issuer: str
    not_after: dt.datetime
    hosts: tuple[str, ...]
    signed_by_ca: bool
    is_ca: bool


def files(directory: str | os.PathLike[str], name: str) -> CertFiles:
    """The certificate and key paths of ``name`` in ``directory``."""
    d = Path(directory)
    return CertFiles(d / f"{name}.pem", d / f"{name}.key")


def init_ca(directory: str | os.PathLike[str], *, force: bool = False) -> CertFiles:
    """Make a CA in ``directory`` (created if missing; its parent must exist).

    Raises
    ------
    CertError
        If the parent directory is missing, or a CA is already there and not ``force``.
    """
    d = Path(directory)
    if not d.parent.is_dir():
        raise CertError(f"no directory {str(d.parent)!r} to make {str(d)!r} in")
    d.mkdir(mode=0o700, exist_ok=True)
    out = files(d, CA_NAME)
    _refuse_overwrite(out, force)
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, ORGANISATION),
            x509.NameAttribute(NameOID.COMMON_NAME, f"{ORGANISATION} link CA"),
        ]
    )
    now = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=CA_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_ca_key_usage(), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    _write(out, cert, key)
    return out


def issue(
    directory: str | os.PathLike[str],
    name: str,
    role: str,
    *,
    hosts: tuple[str, ...] = (),
    days: int = DEFAULT_DAYS,
    force: bool = False,
) -> CertFiles:
    """Issue ``<name>.pem``/``<name>.key`` for ``role``, signed by the CA in ``directory``.

    ``hosts`` (IP addresses or DNS names) are the names a router holding this
    certificate is reached by (checked by Zenoh on connect), besides localhost.

    Raises
    ------
    CertError
        For an unknown role, a bad name, host or ``days``, a missing or corrupt CA, or
        existing files without ``force``.
    """
    if role not in ROLES:
        raise CertError(f"unknown role {role!r}; one of {', '.join(ROLES)}")
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name) or name == CA_NAME:
        raise CertError(
            f"name must be 1-64 letters, digits, '_', '.', '-' (not 'ca'), got {name!r}"
        )
    if not isinstance(days, int) or not 1 <= days <= CA_DAYS:
        raise CertError(f"days must be in [1, {CA_DAYS}], got {days!r}")
    ca_cert, ca_key = load_ca(directory)
    out = files(directory, name)
    _refuse_overwrite(out, force)
    sans = _san_list((*DEFAULT_HOSTS, *hosts))
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, ORGANISATION),
            x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, name),
            x509.NameAttribute(NameOID.COMMON_NAME, role),
        ]
    )
    now = _now()
    not_after = min(now + dt.timedelta(days=days), ca_cert.not_valid_after_utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(not_after)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_leaf_key_usage(), critical=True)
        # Routers are TLS servers and clients at once (listen and connect): both usages.
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            False,
        )
        .add_extension(x509.SubjectAlternativeName(sans), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    _write(out, cert, key)
    return out


def load_ca(
    directory: str | os.PathLike[str],
) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """The CA certificate and key of ``directory``.

    Raises
    ------
    CertError
        If the directory or either file is missing or unreadable.
    """
    d = Path(directory)
    if not d.is_dir():
        raise CertError(f"no directory {str(d)!r} (make a CA with: helipad certs init DIR)")
    ca = files(d, CA_NAME)
    cert = load_cert(ca.cert)
    try:
        key = serialization.load_pem_private_key(ca.key.read_bytes(), password=None)
    except FileNotFoundError:
        raise CertError(f"no CA key {str(ca.key)!r}") from None
    except (ValueError, TypeError, OSError) as exc:
        raise CertError(f"cannot read the CA key {str(ca.key)!r}: {exc}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise CertError(f"the CA key {str(ca.key)!r} is not an EC key")
    return cert, key


def load_cert(path: str | os.PathLike[str]) -> x509.Certificate:
    """One PEM certificate.

    Raises
    ------
    CertError
        If it is missing or not a PEM certificate.
    """
    p = Path(path)
    try:
        return x509.load_pem_x509_certificate(p.read_bytes())
    except FileNotFoundError:
        raise CertError(f"no certificate {str(p)!r}") from None
    except IsADirectoryError:
        raise CertError(f"{str(p)!r} is a directory, not a certificate") from None
    except (ValueError, OSError) as exc:
        why = str(exc).split(". See ")[0].split("\n")[0]
        raise CertError(f"{str(p)!r} is not a readable PEM certificate ({why})") from None


def show(directory: str | os.PathLike[str]) -> list[CertInfo]:
    """Every certificate in ``directory`` (the CA first), checked against the CA.

    Raises
    ------
    CertError
        If the directory is missing, holds no CA, or a certificate is corrupt.
    """
    d = Path(directory)
    if not d.is_dir():
        raise CertError(f"no directory {str(d)!r}")
    ca_cert = load_cert(files(d, CA_NAME).cert)
    infos = [_info(CA_NAME, ca_cert, ca_cert)]
    for path in sorted(d.glob("*.pem")):
        if path.stem != CA_NAME:
            infos.append(_info(path.stem, load_cert(path), ca_cert))
    return infos


def _info(name: str, cert: x509.Certificate, ca_cert: x509.Certificate) -> CertInfo:
    cns = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    cn = str(cns[0].value) if cns else None
    try:
        sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        hosts = tuple(
            str(v)
            for v in (
                *sans.get_values_for_type(x509.DNSName),
                *sans.get_values_for_type(x509.IPAddress),
            )
        )
    except x509.ExtensionNotFound:
        hosts = ()
    try:
        is_ca = cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    except x509.ExtensionNotFound:
        is_ca = False
    return CertInfo(
        name=name,
        subject=cert.subject.rfc4514_string(),
        role=cn if cn in ROLES and not is_ca else None,
        issuer=cert.issuer.rfc4514_string(),
        not_after=cert.not_valid_after_utc,
        hosts=hosts,
        signed_by_ca=_signed_by(cert, ca_cert),
        is_ca=is_ca,
    )


def _signed_by(cert: x509.Certificate, ca_cert: x509.Certificate) -> bool:
    try:
        cert.verify_directly_issued_by(ca_cert)
    except (ValueError, TypeError, InvalidSignature):
        return False
    return True


def _san_list(hosts: tuple[str, ...]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for host in dict.fromkeys(hosts):
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(host)))
            continue
        except ValueError:
            pass
        if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9\-.]{0,251}[A-Za-z0-9])?", host):
            raise CertError(f"host must be an IP address or a DNS name, got {host!r}")
        out.append(x509.DNSName(host))
    return out


def _refuse_overwrite(out: CertFiles, force: bool) -> None:
    if force:
        return
    for path in (out.cert, out.key):
        if path.exists():
            raise CertError(f"{str(path)!r} exists; give --force to replace it")


def _write(out: CertFiles, cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> None:
    key_pem = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    # The key is created 0600 (never world-readable, not even for an instant), then replaced.
    tmp = out.key.with_name(out.key.name + ".tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as handle:
        handle.write(key_pem)
    os.chmod(tmp, 0o600)
    os.replace(tmp, out.key)
    out.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _ca_key_usage() -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=True,
        crl_sign=True,
        encipher_only=False,
        decipher_only=False,
    )


def _leaf_key_usage() -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=True,
        key_cert_sign=False,
        crl_sign=False,
        encipher_only=False,
        decipher_only=False,
    )


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def make_run_certs(directory: str | os.PathLike[str]) -> Path:
    """A fresh CA and one certificate per role, named after it (``air.pem``, ...).

    What ``helipad up --split`` and the tests use: thrown away with ``directory``.
    """
    d = Path(directory)
    init_ca(d, force=True)
    for role in ROLES:
        issue(d, role, role, force=True)
    return d
