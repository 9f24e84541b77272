"""A real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, each a
separate process, and ``sensectl sweep --executor dask --scheduler ADDR`` in another.

The sweep must equal the process pool's bit for bit (timing columns aside), and every worker
must have been warmed by the sweep's worker plugin before its first run. The workers start as
the README says, from an environment without the numeric pins, ``--preload-nanny sensectl``
setting them before the worker process (and its numpy) starts.

The same against a TLS scheduler and worker with self-signed certificates made here: the sweep
reaches it with ``--tls-ca/--tls-cert/--tls-key`` or with Dask's own TLS configuration, bit for
bit as the pool; the scheduler refuses a plain ``tcp://`` client and one of another CA; a bad
TLS set-up stops the sweep in one line that names the option, before anything connects.
"""

from __future__ import annotations

import datetime
import importlib.util
import json
import os
import shutil
import ssl
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from cli_helpers import QUICK, SEEDS, DaskCluster, assert_same_results, invoke, reference_dir

import sensectl
from sensectl import numeric_env, results
from sensectl.runresult import NUMERIC_ENV
from sensectl.sweep.executors import WARM_UP_PLUGIN
from sensectl.sweep.tls import DASK_KEYS, TLSConfigError, TLSFiles, client_security

#: Workers of the cluster.
WORKERS = 2
#: Seconds the workers may take to join the scheduler (imports on a loaded 2-core machine).
JOIN_TIMEOUT_S = 120


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    distributed = pytest.importorskip("distributed")
    running = DaskCluster(tmp_path / "dask.log", pin_by_preload=True)
    running.start(workers=WORKERS)
    try:
        # both workers must have joined, or the sweep could run on the first one alone
        with distributed.Client(running.address, timeout=JOIN_TIMEOUT_S) as client:
            client.wait_for_workers(WORKERS, timeout=JOIN_TIMEOUT_S)
        yield running
    finally:
        running.stop()


def test_a_sweep_on_a_real_cluster_equals_the_process_pool_sweep_bit_for_bit(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, cluster: DaskCluster
) -> None:
    reference = reference_dir(tmp_path_factory)  # quick.toml on 2 process-pool workers
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "sensectl.cli", "sweep", str(QUICK), "--seeds", str(SEEDS),
         "--executor", "dask", "--scheduler", cluster.address, "--connect-timeout", "60",
         "--no-record", "--quiet", "--out", str(out)],
        capture_output=True, text=True, timeout=600, env=dict(os.environ))
    assert done.returncode == 0, done.stderr
    assert_same_results(out, reference)
    invocation = json.loads((out / results.MANIFEST).read_text())["invocation"]
    assert (invocation["executor"], invocation["scheduler"]) == ("dask", cluster.address)
    log = cluster.log.read_text()
    assert log.count(f"Starting Worker plugin {WARM_UP_PLUGIN}") == WORKERS, log[-3000:]
    # the workers computed in this process's numeric environment, pinned before numpy loaded
    here = numeric_env.fingerprint()["id"]
    rows = [row for _, row in results.iter_run_summaries(out)]
    assert {row[NUMERIC_ENV] for row in rows} == {here}
    distributed = pytest.importorskip("distributed")
    pinned = tuple(sensectl.NUMERIC_PINS)

    def start_environment() -> dict[str, str]:
        """In a worker: the pinned variables of the environment its process started with
        (Linux's ``/proc/self/environ``, which later changes of ``os.environ`` do not touch):
        what numpy and OpenBLAS read when the worker loaded them, before it imported sensectl.
        A nested function, so that it travels by value (the workers cannot import tests)."""
        start = open("/proc/self/environ", "rb").read().decode(errors="replace").split("\0")
        env = dict(item.split("=", 1) for item in start if "=" in item)
        return {k: env[k] for k in pinned if k in env}

    with distributed.Client(cluster.address, timeout=JOIN_TIMEOUT_S) as client:
        seen = client.run(start_environment)
    assert len(seen) == WORKERS
    assert all(env == {k: os.environ[k] for k in sensectl.NUMERIC_PINS} for env in seen.values())



# --- TLS: a scheduler and a worker that speak only TLS ----------------------------------------

#: Seconds a plain tcp:// client may wait for the TLS scheduler (it is reset at once here).
PLAIN_TIMEOUT_S = 5


@dataclass(frozen=True)
class Certificates:
    """A self-signed CA (``ca_key``: its key) and one certificate it signed, with its key
    (``files``: what the scheduler, the worker and the client all use), and that key
    encrypted with a passphrase (``encrypted_key``)."""

    files: TLSFiles
    ca_key: Path
    encrypted_key: Path


def make_certificates(folder: Path) -> Certificates:
    """Certificates in ``folder``, made with the ``cryptography`` package when it is installed,
    else with the ``openssl`` command (the README's commands); the test skips without either."""
    folder.mkdir(parents=True, exist_ok=True)
    if importlib.util.find_spec("cryptography") is not None:
        _cryptography_certificates(folder)
    elif shutil.which("openssl") is not None:
        _openssl_certificates(folder)
    else:
        pytest.skip("self-signed certificates need the cryptography package or openssl")
    return Certificates(TLSFiles(folder / "ca.pem", folder / "node.pem", folder / "node.key"),
                        folder / "ca.key", folder / "encrypted.key")


def _openssl_certificates(folder: Path) -> None:
    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True)

    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out",
            "ca.pem", "-days", "2", "-subj", "/CN=sensectl test CA")
    openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "node.key", "-out", "node.csr",
            "-subj", "/CN=sensectl test node")
    openssl("x509", "-req", "-in", "node.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
            "-set_serial", "1", "-days", "2", "-out", "node.pem")
    openssl("pkey", "-in", "node.key", "-aes256", "-passout", "pass:secret", "-out",
            "encrypted.key")


def _cryptography_certificates(folder: Path) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)

    def name(common: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common)])

    def certificate(subject: str, key: rsa.RSAPrivateKey, signer: rsa.RSAPrivateKey,
                    *, ca: bool) -> bytes:
        built = (x509.CertificateBuilder().subject_name(name(subject))
                 .issuer_name(name("sensectl test CA")).public_key(key.public_key())
                 .serial_number(x509.random_serial_number())
                 .not_valid_before(now - datetime.timedelta(minutes=5))
                 .not_valid_after(now + datetime.timedelta(days=2))
                 .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
                 .sign(signer, hashes.SHA256()))
        return built.public_bytes(serialization.Encoding.PEM)

    def private(key: rsa.RSAPrivateKey, encryption: Any) -> bytes:
        return key.private_bytes(serialization.Encoding.PEM,
                                 serialization.PrivateFormat.PKCS8, encryption)

    ca_key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    node_key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    (folder / "ca.pem").write_bytes(certificate("sensectl test CA", ca_key, ca_key, ca=True))
    (folder / "node.pem").write_bytes(certificate("sensectl test node", node_key, ca_key,
                                                  ca=False))
    (folder / "ca.key").write_bytes(private(ca_key, serialization.NoEncryption()))
    (folder / "node.key").write_bytes(private(node_key, serialization.NoEncryption()))
    (folder / "encrypted.key").write_bytes(
        private(node_key, serialization.BestAvailableEncryption(b"secret")))


def tls_options(files: TLSFiles) -> list[str]:
    """The sweep's options for the client's certificates."""
    return ["--tls-ca", str(files.ca), "--tls-cert", str(files.cert), "--tls-key", str(files.key)]


def sweep_on(address: str, out: Path, *options: str,
             env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``sensectl sweep`` of the reference's runs on the Dask scheduler at ``address``, in a
    process of its own."""
    return subprocess.run(
        [sys.executable, "-m", "sensectl.cli", "sweep", str(QUICK), "--seeds", str(SEEDS),
         "--executor", "dask", "--scheduler", address, "--no-record", "--quiet", "--out",
         str(out), *options],
        capture_output=True, text=True, timeout=600, env=env or dict(os.environ))


def one_error(done: subprocess.CompletedProcess[str]) -> str:
    """The one ``error:`` line of a command that exited 2 (without the prefix)."""
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0].removeprefix("error: ")


@pytest.fixture(scope="module")
def certificates(tmp_path_factory: pytest.TempPathFactory) -> Certificates:
    return make_certificates(tmp_path_factory.mktemp("tls"))


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory: pytest.TempPathFactory,
                certificates: Certificates) -> Iterator[DaskCluster]:
    """A TLS scheduler and one worker (started as the README says), shared by the module."""
    distributed = pytest.importorskip("distributed")
    from distributed.security import Security

    files = certificates.files
    running = DaskCluster(tmp_path_factory.mktemp("tls-cluster") / "dask.log",
                          pin_by_preload=True, tls=files)
    running.start(workers=1)
    try:
        security = Security(require_encryption=True, tls_ca_file=str(files.ca),
                            tls_client_cert=str(files.cert), tls_client_key=str(files.key))
        with distributed.Client(running.address, timeout=JOIN_TIMEOUT_S,
                                security=security) as client:
            client.wait_for_workers(1, timeout=JOIN_TIMEOUT_S)
        yield running
    finally:
        running.stop()


def test_a_sweep_on_a_tls_cluster_equals_the_process_pool_sweep_bit_for_bit(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, tls_cluster: DaskCluster,
    certificates: Certificates,
) -> None:
    reference = reference_dir(tmp_path_factory)
    assert tls_cluster.address.startswith("tls://")
    out = tmp_path / "out"
    done = sweep_on(tls_cluster.address, out, "--connect-timeout", "60",
                    *tls_options(certificates.files))
    assert done.returncode == 0, done.stderr
    assert_same_results(out, reference)
    invocation = json.loads((out / results.MANIFEST).read_text())["invocation"]
    assert invocation["scheduler"] == tls_cluster.address


def test_dask_s_own_tls_configuration_reaches_the_tls_cluster(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, tls_cluster: DaskCluster,
    certificates: Certificates,
) -> None:
    """No --tls-* options: the client's certificates come from Dask's configuration (here its
    environment variables, as a YAML file would give them)."""
    reference = reference_dir(tmp_path_factory)
    files = certificates.files
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TLS__CA_FILE": str(files.ca),
           "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": str(files.cert),
           "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY": str(files.key)}
    out = tmp_path / "out"
    done = sweep_on(tls_cluster.address, out, "--connect-timeout", "60", env=env)
    assert done.returncode == 0, done.stderr
    assert_same_results(out, reference)


def test_the_tls_scheduler_refuses_a_plain_tcp_client(tmp_path: Path,
                                                      tls_cluster: DaskCluster) -> None:
    distributed = pytest.importorskip("distributed")
    plain = tls_cluster.address.replace("tls://", "tcp://")
    start = time.monotonic()
    with pytest.raises(OSError):  # reset at once (CommClosedError), or a TimeoutError
        distributed.Client(plain, timeout=PLAIN_TIMEOUT_S)
    assert time.monotonic() - start < PLAIN_TIMEOUT_S + 5
    # the sweep given that address says so, in one line, and writes nothing
    out = tmp_path / "out"
    done = sweep_on(plain, out, "--connect-timeout", str(PLAIN_TIMEOUT_S))
    line = one_error(done)
    assert line.startswith(f"--scheduler: cannot reach the Dask scheduler at {plain}"), line
    assert "give its tls:// address" in line
    assert not out.exists()


def test_the_tls_scheduler_refuses_a_client_of_another_ca(
    tmp_path: Path, tls_cluster: DaskCluster,
) -> None:
    other = make_certificates(tmp_path / "other")
    out = tmp_path / "out"
    done = sweep_on(tls_cluster.address, out, "--connect-timeout", "20",
                    *tls_options(other.files))
    line = one_error(done)
    assert line.startswith(f"--scheduler: the TLS handshake with the Dask scheduler at "
                           f"{tls_cluster.address} failed ("), line
    assert not out.exists()


#: Each bad TLS set-up, its options ({ca}, {cert}, {key}, {ca_key}, {encrypted}, {missing},
#: {folder}: the certificates' paths), the Dask configuration it runs with and the start of
#: its one error line. The address has nothing behind it: each is refused before connecting.
BAD_TLS = {
    "no-certificates": ([], {}, "--scheduler: tls://127.0.0.1:1 is a TLS address, but no TLS "
                                "certificates are given and the Dask configuration sets none"),
    "unreadable-ca": (["--tls-ca", "{missing}", "--tls-cert", "{cert}", "--tls-key", "{key}"],
                      {}, "--tls-ca: cannot read {missing} (no such file or folder)"),
    "unreadable-cert": (["--tls-ca", "{ca}", "--tls-cert", "{folder}", "--tls-key", "{key}"],
                        {}, "--tls-cert: cannot read {folder} (is a directory)"),
    "unreadable-key": (["--tls-ca", "{ca}", "--tls-cert", "{cert}", "--tls-key", "{missing}"],
                       {}, "--tls-key: cannot read {missing} (no such file or folder)"),
    "ca-not-a-certificate": (["--tls-ca", "{key}", "--tls-cert", "{cert}", "--tls-key", "{key}"],
                             {}, "--tls-ca: {key} holds no PEM certificate"),
    "key-of-another-certificate": (
        ["--tls-ca", "{ca}", "--tls-cert", "{cert}", "--tls-key", "{ca_key}"], {},
        "--tls-key: the key in {ca_key} is not the key of the certificate {cert}"),
    "encrypted-key": (["--tls-ca", "{ca}", "--tls-cert", "{cert}", "--tls-key", "{encrypted}"],
                      {}, "--tls-key: the key in {encrypted} is encrypted"),
    "not-all-three": (["--tls-ca", "{ca}", "--tls-cert", "{cert}"], {},
                      "--tls-ca, --tls-cert and --tls-key go together: --tls-key is missing"),
    "plain-address": (["--scheduler", "tcp://127.0.0.1:1", "--tls-ca", "{ca}", "--tls-cert",
                       "{cert}", "--tls-key", "{key}"], {},
                      "--tls-ca, --tls-cert and --tls-key need a tls:// --scheduler "
                      "(got tcp://127.0.0.1:1)"),
    "unreadable-configured-cert": (
        [], {"distributed.comm.tls.ca-file": "{ca}", "distributed.comm.tls.client.cert":
             "{missing}", "distributed.comm.tls.client.key": "{key}"},
        "--scheduler: distributed.comm.tls.client.cert (Dask configuration): cannot read "
        "{missing}"),
}


@pytest.mark.parametrize("case", list(BAD_TLS))
def test_a_bad_tls_set_up_is_one_error_line_naming_the_option(
    case: str, tmp_path: Path, certificates: Certificates,
) -> None:
    pytest.importorskip("distributed")  # first: its defaults join Dask's configuration
    import dask

    files = certificates.files
    paths = {"ca": files.ca, "cert": files.cert, "key": files.key,
             "ca_key": certificates.ca_key, "encrypted": certificates.encrypted_key,
             "missing": tmp_path / "missing.pem", "folder": tmp_path}
    options, config, expected = BAD_TLS[case]
    args = [option.format(**paths) for option in options]
    if "--scheduler" not in args:
        args = ["--scheduler", "tls://127.0.0.1:1", *args]
    unset = {key: None for key in DASK_KEYS.values()}  # whatever the machine's Dask config says
    out = tmp_path / "out"
    with dask.config.set({**unset, **{k: v.format(**paths) for k, v in config.items()}}):
        result = invoke("sweep", QUICK, "--seeds", "1", "--executor", "dask", *args,
                        "--connect-timeout", "1", "--no-record", "--quiet", "--out", out)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: {expected.format(**paths)}"), lines[0]
    assert not out.exists()


def test_dask_s_tls_configuration_may_hold_the_certificates_themselves(
    certificates: Certificates,
) -> None:
    """Dask accepts PEM text instead of paths in its configuration; so does the check."""
    pytest.importorskip("distributed")  # first: its defaults join Dask's configuration
    import dask

    files = certificates.files
    texts = {key: path.read_text() for key, path in zip(DASK_KEYS.values(),
                                                          (files.ca, files.cert, files.key),
                                                          strict=True)}
    with dask.config.set(texts):
        security = client_security("tls://127.0.0.1:1", None)
        context = security.get_connection_args("client")["ssl_context"]
    assert security.require_encryption
    assert isinstance(context, ssl.SSLContext) and context.verify_mode == ssl.CERT_REQUIRED
    with dask.config.set({**texts, DASK_KEYS["key"]: certificates.ca_key.read_text()}):
        with pytest.raises(TLSConfigError, match="is not the key of the certificate"):
            client_security("tls://127.0.0.1:1", None)
