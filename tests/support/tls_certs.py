"""Throw-away TLS material for tests: a CA, a server cert for 127.0.0.1/localhost, a client cert.

Generic (Redis TLS tests, gRPC TLS tests...): it only runs the ``openssl`` CLI::

    certs = make_certs(tmp_path)            # -> CertPaths
    certs.ca_cert, certs.server_cert, certs.server_key, certs.client_cert, certs.client_key

Keys are EC P-256 (fast to generate, accepted by OpenSSL, Python ``ssl`` and gRPC),
written unencrypted in PEM (PKCS#8).  The server certificate carries
``subjectAltName = DNS:localhost, IP:127.0.0.1`` and ``extendedKeyUsage = serverAuth``;
the client certificate ``extendedKeyUsage = clientAuth`` and CN ``client_cn``.  Every
certificate is valid from now for ``days`` days (the CA one day longer).

Two calls with two folders give two unrelated CAs (a "wrong CA" test).
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class CertPaths:
    """Where :func:`make_certs` wrote each PEM file."""

    dir: Path
    ca_cert: Path
    ca_key: Path
    server_cert: Path
    server_key: Path
    client_cert: Path
    client_key: Path


def openssl_available() -> bool:
    return shutil.which("openssl") is not None


def _run(*args: str | Path, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise RuntimeError("the openssl CLI is not installed")
    proc = subprocess.run(
        [exe, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=60
    )
    if proc.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {proc.stderr.strip()}")


_EC = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")


def _leaf(
    d: Path, name: str, cn: str, ext: str, days: int, ca_cert: Path, ca_key: Path
) -> tuple[Path, Path]:
    key, csr, crt, extfile = (d / f"{name}.{s}" for s in ("key", "csr", "crt", "ext"))
    extfile.write_text(
        "basicConstraints = critical, CA:FALSE\n"
        "keyUsage = critical, digitalSignature, keyEncipherment\n"
        "subjectKeyIdentifier = hash\n"
        "authorityKeyIdentifier = keyid, issuer\n" + ext
    )
    _run("req", *_EC, "-keyout", key, "-out", csr, "-subj", f"/CN={cn}", cwd=d)
    _run("x509", "-req", "-in", csr, "-CA", ca_cert, "-CAkey", ca_key, "-CAcreateserial",
         "-out", crt, "-days", str(days), "-sha256", "-extfile", extfile, cwd=d)  # fmt: skip
    csr.unlink()
    extfile.unlink()
    return crt, key


def make_certs(
    directory: str | Path,
    *,
    days: int = 2,
    server_cn: str = "localhost",
    client_cn: str = "graspose-test-client",
    ca_cn: str = "graspose test CA",
) -> CertPaths:
    """Write ``ca.crt/key``, ``server.crt/key`` and ``client.crt/key`` in ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    ca_cert, ca_key = d / "ca.crt", d / "ca.key"
    _run("req", "-x509", *_EC, "-keyout", ca_key, "-out", ca_cert, "-days", str(days + 1),
         "-sha256", "-subj", f"/CN={ca_cn}",
         "-addext", "basicConstraints=critical,CA:TRUE",
         "-addext", "keyUsage=critical,keyCertSign,cRLSign",
         "-addext", "subjectKeyIdentifier=hash", cwd=d)  # fmt: skip
    server_cert, server_key = _leaf(
        d, "server", server_cn,
        "extendedKeyUsage = serverAuth\nsubjectAltName = DNS:localhost, IP:127.0.0.1\n",
        days, ca_cert, ca_key,
    )  # fmt: skip
    client_cert, client_key = _leaf(
        d, "client", client_cn, "extendedKeyUsage = clientAuth\n", days, ca_cert, ca_key
    )
    for key in (ca_key, server_key, client_key):
        key.chmod(0o600)
    return CertPaths(d, ca_cert, ca_key, server_cert, server_key, client_cert, client_key)
