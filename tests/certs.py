"""Test certificates for Zenoh mutual TLS: a throw-away CA that signs leaf certificates for
127.0.0.1 / localhost, and the Zenoh config sections that use them (shared by the integration and
end-to-end security tests)."""

from __future__ import annotations

import datetime
import ipaddress
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID


@dataclass(frozen=True)
class Identity:
    key: Path
    cert: Path


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write(
    directory: Path, stem: str, key: ec.EllipticCurvePrivateKey, cert: x509.Certificate
) -> Identity:
    ident = Identity(directory / f"{stem}.key", directory / f"{stem}.pem")
    ident.key.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    ident.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return ident


class Authority:
    """A test certificate authority that signs leaf certificates for 127.0.0.1 / localhost."""

    def __init__(self, directory: Path, cn: str) -> None:
        self.directory = directory
        self.key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.timezone.utc)
        self.cert = (
            x509.CertificateBuilder()
            .subject_name(_name(cn))
            .issuer_name(_name(cn))
            .public_key(self.key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(hours=1))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    key_cert_sign=True,
                    crl_sign=True,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .sign(self.key, hashes.SHA256())
        )
        self.path = _write(directory, cn.replace(" ", "_"), self.key, self.cert).cert

    def issue(self, cn: str) -> Identity:
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.timezone.utc)
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(cn))
            .issuer_name(self.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(hours=1))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(
                x509.SubjectAlternativeName(
                    [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
                ),
                critical=False,
            )
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .sign(self.key, hashes.SHA256())
        )
        return _write(self.directory, cn, key, cert)


def tls_section(ca: Path, me: Identity | None) -> dict[str, Any]:
    """transport/link/tls for mutual TLS: trust ``ca``, present ``me`` both ways."""
    tls: dict[str, Any] = {"root_ca_certificate": str(ca), "enable_mtls": True}
    if me is not None:
        tls.update(
            listen_private_key=str(me.key),
            listen_certificate=str(me.cert),
            connect_private_key=str(me.key),
            connect_certificate=str(me.cert),
        )
    return {"link": {"tls": tls}}


def peer_config(connect: str, extra: dict[str, Any], zid: str | None = None) -> zenoh.Config:
    body: dict[str, Any] = {
        "mode": "peer",
        "connect": {"endpoints": [connect]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}},
        **extra,
    }
    if zid is not None:
        body["id"] = zid
    return zenoh.Config.from_json5(json.dumps(body))
