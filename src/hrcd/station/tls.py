"""The station's HTTPS: a self-signed certificate made on first start beside the station
file (as the OPC UA one is), or one the plant gives; whether a host is loopback (where
plain HTTP is allowed without saying so)."""

from __future__ import annotations

import datetime
import ipaddress
import os
from pathlib import Path

from hrcd.station.errors import StationError

__all__ = ["CERT_DAYS", "https_files", "is_loopback", "load_or_create_certificate"]

CERT_DAYS = 3650
"""A made certificate's validity: the station's life; a plant replaces it with its own CA's."""


def https_files(db: Path) -> tuple[Path, Path]:
    """The station's HTTPS certificate and private key (PEM), beside its file."""
    return db.with_name(db.name + ".https.pem"), db.with_name(db.name + ".https.key")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_or_create_certificate(db: Path, host: str) -> tuple[Path, Path]:
    """The certificate and key beside ``db``; made (self-signed, for ``host``, localhost and
    127.0.0.1, the key mode 0600) where they do not exist yet."""
    cert, key = https_files(db)
    if cert.exists() and key.exists():
        return cert, key
    if cert.exists() or key.exists():
        missing = key if cert.exists() else cert
        raise StationError(f"{missing}: missing beside {cert if missing == key else key}")
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    private = ec.generate_private_key(ec.SECP256R1())
    names: list[x509.GeneralName] = [x509.DNSName("localhost")]
    addresses = {"127.0.0.1", "::1"}
    try:
        addresses.add(str(ipaddress.ip_address(host)))
    except ValueError:
        if host not in ("", "localhost"):
            names.append(x509.DNSName(host))
    names += [x509.IPAddress(ipaddress.ip_address(a)) for a in sorted(addresses)]
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"hrcd station {db.name}")])
    now = datetime.datetime.now(datetime.UTC)
    certificate = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(private.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(private, hashes.SHA256())
    )
    try:
        fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(
                private.private_bytes(
                    serialization.Encoding.PEM,
                    serialization.PrivateFormat.PKCS8,
                    serialization.NoEncryption(),
                )
            )
        cert.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    except OSError as exc:
        raise StationError(f"{key}: cannot write the HTTPS key ({exc.strerror})") from None
    return cert, key
