"""TLS to a Dask scheduler at a ``tls://`` address: the sweep's client certificates, checked
before anything connects.

They come from the sweep's own files (:class:`TLSFiles`: the cluster's CA certificate, the
client's certificate and its key, the command line's ``--tls-ca/--tls-cert/--tls-key``) or, when
none are given, from Dask's own configuration (:data:`DASK_KEYS`: ``distributed.comm.tls.ca-file``,
``distributed.comm.tls.client.cert`` and ``.key``, from its YAML files or the
``DASK_DISTRIBUTED__COMM__TLS__...`` variables; the key may be left out when the certificate file
holds it, and either may be PEM text instead of a path, as Dask allows). :func:`client_security`
reads and checks them (each readable and PEM, the key that of the certificate and not encrypted:
Dask would ask for its passphrase on the terminal) and returns the ``distributed.security.
Security`` the client connects with, encryption required (the client refuses any plain
``tcp://`` communication). A ``tls://`` address without certificates, certificates without a
``tls://`` address, an unreadable or unusable file: :class:`TLSConfigError`, nothing written.

The scheduler and the workers have their own certificates (``dask scheduler`` and ``dask worker``
``--tls-ca-file --tls-cert --tls-key``). Each side accepts the other's certificate when the CA
signed it; Dask checks no host name (the CA is the cluster's own).
"""

from __future__ import annotations

import contextlib
import ssl
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from sensectl.sweep.faults import os_error_fact
from sensectl.sweep.folder import SweepError

#: The scheme of a Dask address whose communication is TLS.
TLS_SCHEME = "tls://"

#: The client's three TLS files: the CA certificate, the client's certificate, its key.
TLSRole = Literal["ca", "cert", "key"]

#: Dask's configuration key of each file, read when the sweep is given no files.
DASK_KEYS: dict[TLSRole, str] = {
    "ca": "distributed.comm.tls.ca-file",
    "cert": "distributed.comm.tls.client.cert",
    "key": "distributed.comm.tls.client.key",
}

#: What is wrong: no certificates for a ``tls://`` address (``missing``), certificates for an
#: address that is not one (``scheme``), a file that cannot be read or used (``file``: ``role``
#: says which), another TLS setting of the Dask configuration that Dask rejects (``config``).
TLSProblem = Literal["missing", "scheme", "file", "config"]


@dataclass(frozen=True)
class TLSFiles:
    """The client's TLS files (PEM): ``ca`` the CA certificate(s) that signed the scheduler's
    certificate, ``cert`` the client's certificate (signed by a CA the scheduler trusts), ``key``
    its private key, unencrypted."""

    ca: Path
    cert: Path
    key: Path


class TLSConfigError(SweepError):
    """The client's TLS certificates are missing or unusable (nothing was written).

    ``kind`` says what is wrong (:data:`TLSProblem`), ``role`` which file (``None`` unless
    ``kind`` is ``"file"``), ``setting`` the Dask configuration key that named it (``None``: a
    file of :class:`TLSFiles`). The message names the path (and the key), not the option."""

    def __init__(self, problem: str, kind: TLSProblem, role: TLSRole | None = None,
                 setting: str | None = None) -> None:
        super().__init__(problem)
        self.kind = kind
        self.role = role
        self.setting = setting


def uses_tls(address: str | None) -> bool:
    """Whether ``address`` is a Dask address of the ``tls://`` scheme."""
    return address is not None and address.startswith(TLS_SCHEME)


def client_security(scheduler: str | None, files: TLSFiles | None) -> Any:
    """The ``distributed.security.Security`` to reach ``scheduler`` with (encryption required),
    from ``files`` or else Dask's configuration; ``None`` for an address that is not ``tls://``
    given no files (and for the local cluster, ``scheduler`` ``None``).

    Raises
    ------
    TLSConfigError
        A ``tls://`` address without certificates, files for another address, a file that
        cannot be read, is not PEM, an encrypted key or one that is not the certificate's.
    """
    if not uses_tls(scheduler):
        if files is not None:
            where = (f"the scheduler address {scheduler} is not a {TLS_SCHEME} one"
                     if scheduler is not None else "no scheduler address is given")
            raise TLSConfigError(f"TLS certificates are given, but {where}", "scheme")
        return None
    import dask
    import distributed.security

    security: Any = distributed.security.Security  # untyped
    settings: dict[TLSRole, str] | None = None
    if files is not None:
        values: dict[TLSRole, str | None] = {"ca": str(files.ca), "cert": str(files.cert),
                                             "key": str(files.key)}
    else:
        settings = DASK_KEYS
        values = {role: _setting(dask.config.get(key, None)) for role, key in settings.items()}
        if values["ca"] is None or values["cert"] is None:
            found = [settings[role] for role in ("ca", "cert") if values[role] is not None]
            unset = [settings[role] for role in ("ca", "cert") if values[role] is None]
            config = (f"sets {found[0]} but not {unset[0]}" if found else "sets none")
            raise TLSConfigError(f"{scheduler} is a TLS address, but no TLS certificates are "
                                 f"given and the Dask configuration {config}", "missing")
    _check(values, settings)
    try:
        return security(require_encryption=True, tls_ca_file=values["ca"],
                        tls_client_cert=values["cert"], tls_client_key=values["key"])
    except (ValueError, TypeError) as exc:  # e.g. distributed.comm.tls.min-version
        raise TLSConfigError(f"the Dask configuration's TLS settings: {exc}", "config") from exc


def _setting(value: Any) -> str | None:
    """A configured file (a path or PEM text), ``None`` when unset or empty."""
    return str(value) if value not in (None, "") else None


def _check(values: dict[TLSRole, str | None], settings: dict[TLSRole, str] | None) -> None:
    """Raise :class:`TLSConfigError` unless the CA certificate and the client's certificate
    and key (``values``: paths or PEM text; the key ``None`` when the certificate file holds
    it) can be read and make an SSL context as Dask makes it. ``settings``: the configuration
    key of each (``None``: files given to the sweep)."""

    def fail(role: TLSRole, problem: str) -> TLSConfigError:
        if settings is None:
            return TLSConfigError(problem, "file", role)
        return TLSConfigError(f"{settings[role]} (Dask configuration): {problem}", "file", role,
                              settings[role])

    texts: dict[TLSRole, str] = {}
    for role, value in values.items():
        if value is None:
            continue
        if _is_pem_text(value):
            texts[role] = value
            continue
        try:
            texts[role] = Path(value).read_text(errors="replace")
        except OSError as exc:
            raise fail(role, f"cannot read {value} ({os_error_fact(exc)})") from exc
    shown = {role: "the PEM text" if _is_pem_text(value) else value
             for role, value in values.items() if value is not None}
    for role in ("ca", "cert"):
        if "-----BEGIN CERTIFICATE-----" not in texts[role]:
            raise fail(role, f"{shown[role]} holds no PEM certificate")
    key_role: TLSRole = "key" if values["key"] is not None else "cert"
    key_text = texts[key_role]
    if "ENCRYPTED" in key_text and "PRIVATE KEY-----" in key_text:
        raise fail(key_role, f"the key in {shown[key_role]} is encrypted: Dask needs it "
                             "unencrypted (openssl pkey -in KEY -out PLAIN_KEY)")
    if "PRIVATE KEY-----" not in key_text:
        problem = (f"{shown['key']} holds no PEM private key" if key_role == "key" else
                   f"no key is given and the certificate file {shown['cert']} holds none")
        raise fail("key", problem)
    ca = values["ca"]
    assert ca is not None and values["cert"] is not None
    try:
        if _is_pem_text(ca):
            context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cadata=ca)
        else:
            context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=ca)
    except ssl.SSLError as exc:
        raise fail("ca", f"{shown['ca']} is not a usable CA certificate ({_ssl_reason(exc)})"
                   ) from exc
    with _as_files(values["cert"], values["key"]) as (cert_path, key_path):
        try:
            context.load_cert_chain(cert_path, key_path, password=_no_passphrase)
        except _Encrypted as exc:
            raise fail(key_role, f"the key in {shown[key_role]} is encrypted: Dask needs it "
                                 "unencrypted") from exc
        except ssl.SSLError as exc:
            if "KEY_VALUES_MISMATCH" in str(exc):
                raise fail(key_role, f"the key in {shown[key_role]} is not the key of the "
                                     f"certificate {shown['cert']}") from exc
            raise fail("cert", f"cannot use the certificate {shown['cert']} "
                               f"({_ssl_reason(exc)})") from exc


def _is_pem_text(value: str) -> bool:
    """Whether a configured value is PEM text rather than a path (Dask's own test)."""
    return "\n" in value


@contextlib.contextmanager
def _as_files(cert: str, key: str | None) -> Iterator[tuple[str, str | None]]:
    """Paths of ``cert`` and ``key``: the paths themselves, or temporary files holding PEM
    text (as Dask loads in-memory certificates), removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="sensectl-tls-") as folder:
        paths: list[str | None] = []
        for name, value in (("cert.pem", cert), ("key.pem", key)):
            if value is not None and _is_pem_text(value):
                path = Path(folder) / name
                path.write_text(value)
                value = str(path)
            paths.append(value)
        assert paths[0] is not None
        yield paths[0], paths[1]


class _Encrypted(Exception):
    """The key asks for a passphrase."""


def _no_passphrase() -> str:
    """The passphrase callback: refuses, so that OpenSSL never prompts on the terminal."""
    raise _Encrypted


def _ssl_reason(exc: ssl.SSLError) -> str:
    """OpenSSL's reason for ``exc`` in a few words (``no certificate or crl found``)."""
    reason = getattr(exc, "reason", None)
    if reason:
        return str(reason).replace("_", " ").lower()
    return str(exc.args[1] if len(exc.args) > 1 else exc)
