"""The deployment's own certificate authority and the certificates it issues (``cryptography``).

``trustpatrol secure init`` (``deploy/secure_init.py``) makes one :class:`CertificateAuthority` per
deployment and issues one certificate per process with :meth:`CertificateAuthority.issue`:

- keys are ECDSA P-256 (what rustls, Zenoh's TLS stack, verifies fastest), written as unencrypted PKCS#8
  PEM (Zenoh reads no passphrase; the files are mode 0600 instead);
- the CA certificate is self-signed, ``CA:TRUE, pathlen:0`` (it signs end certificates only);
- an end certificate names its process in the subject's common name (the router's access control keys
  on it: ``cert_common_names``), carries the extended key usage of its side (``clientAuth`` for every
  process, ``serverAuth`` too for the router) and a subject alternative name: the router's the host
  names and addresses clients dial (a client checks it against its ``tls/HOST:PORT`` endpoint), every
  other process its own name as a DNS name;
- validity starts five minutes in the past (hosts whose clocks differ a little still accept a fresh
  certificate) and lasts ``days``.
"""

from __future__ import annotations

import datetime
import ipaddress
from collections.abc import Iterable
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = ["CertificateAuthority", "Issued", "general_name"]

#: How far back a certificate's validity starts, for clocks that differ a little between hosts.
CLOCK_SKEW = datetime.timedelta(minutes=5)


@dataclass(frozen=True)
class Issued:
    """One issued certificate and its private key, both PEM."""

    name: str
    cert_pem: bytes
    key_pem: bytes


def general_name(host: str) -> x509.GeneralName:
    """The SAN entry of ``host``: an IP address if it parses as one, else a DNS name.

    Raises:
        ValueError: ``host`` is empty or holds characters no DNS name has.
    """
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        pass
    if not host or any(c.isspace() or c in "/:*" for c in host):
        raise ValueError(f"{host!r} is neither an IP address nor a DNS name")
    return x509.DNSName(host)


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "trustpatrol"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


class CertificateAuthority:
    """A self-signed CA held in memory: it issues the deployment's certificates and is then forgotten.

    Its private key is never written by ``secure init``: nobody can mint a further certificate for the
    deployment afterwards (adding a robot means a new ``secure init --force`` for every host).
    """

    def __init__(self, common_name: str, *, days: int, now: datetime.datetime | None = None) -> None:
        """Make a new CA key and its self-signed certificate, valid ``days`` from ``now`` (default: now)."""
        if days <= 0:
            raise ValueError(f"days must be positive, got {days}")
        self.days = days
        self._now = now or datetime.datetime.now(datetime.timezone.utc)
        self._key = _new_key()
        public = self._key.public_key()
        self.certificate = (
            self._builder(_name(common_name), _name(common_name), public)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(public), critical=False)
            .sign(self._key, hashes.SHA256())
        )

    @property
    def cert_pem(self) -> bytes:
        """The CA certificate, PEM: every process trusts it (``root_ca_certificate``)."""
        return self.certificate.public_bytes(serialization.Encoding.PEM)

    def _builder(self, subject: x509.Name, issuer: x509.Name,
                 public: ec.EllipticCurvePublicKey) -> x509.CertificateBuilder:
        return (x509.CertificateBuilder()
                .subject_name(subject)
                .issuer_name(issuer)
                .public_key(public)
                .serial_number(x509.random_serial_number())
                .not_valid_before(self._now - CLOCK_SKEW)
                .not_valid_after(self._now + datetime.timedelta(days=self.days)))

    def issue(self, name: str, *, hosts: Iterable[str] = (), server: bool = False) -> Issued:
        """A new key and a certificate for process ``name``, signed by this CA.

        Args:
            name: the process name, the certificate's common name.
            hosts: the subject alternative names (host names or IP addresses; see :func:`general_name`);
                empty: ``name`` as a DNS name.
            server: the router's certificate (``serverAuth`` besides ``clientAuth``).

        Raises:
            ValueError: an empty name or a host that is neither an address nor a DNS name.
        """
        if not name:
            raise ValueError("a certificate needs a non-empty name")
        key = _new_key()
        public = key.public_key()
        usages = [ExtendedKeyUsageOID.CLIENT_AUTH, *([ExtendedKeyUsageOID.SERVER_AUTH] if server else [])]
        sans = [general_name(h) for h in dict.fromkeys(hosts)] or [general_name(name)]
        ca_public = self.certificate.public_key()
        assert isinstance(ca_public, ec.EllipticCurvePublicKey)
        cert = (
            self._builder(_name(name), self.certificate.subject, public)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(public), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_public), critical=False)
            .sign(self._key, hashes.SHA256())
        )
        return Issued(name, cert.public_bytes(serialization.Encoding.PEM), _key_pem(key))
