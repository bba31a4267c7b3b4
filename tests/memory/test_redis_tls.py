"""Redis over TLS (``rediss://``, CA, client certificates) and with a password (``requirepass``).

Real redis-server processes; certificates from :mod:`tls_certs` (the openssl CLI).  The TLS
tests skip, saying why, only when redis-server has no TLS built in or openssl is missing.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pydantic import SecretStr
from test_memory_store import CTX, NS, _round_trip, keys_for

from graspose.app.settings import Settings
from graspose.app.stores import make_store
from memory_store import RedisStore, StoreUnavailableError
from memory_store.redis_store import redact_url
from support.ports import free_port
from support.redis_cluster import resp
from support.redis_server import redis_available
from support.tls_certs import CertPaths, make_certs, openssl_available

pytestmark = [
    pytest.mark.anyio,
    pytest.mark.serial,  # short timeouts and wall-clock bounds: run alone
    pytest.mark.skipif(not redis_available(), reason="redis-server is not installed"),
]
PASSWORD = "pw-Zx81-never-logged"


class NoTlsBuildError(RuntimeError):
    """redis-server rejected the TLS options: it was built without TLS."""


class TlsRedis:
    """A redis-server with only a TLS port (``--port 0``)."""

    def __init__(self, certs: CertPaths, *, auth_clients: bool) -> None:
        self.port = free_port()
        self.dir = Path(tempfile.mkdtemp(prefix="graspose-redis-tls-"))
        exe = shutil.which("redis-server")
        assert exe is not None
        cmd = [exe, "--port", "0", "--tls-port", str(self.port), "--bind", "127.0.0.1",
               "--tls-cert-file", str(certs.server_cert), "--tls-key-file", str(certs.server_key),
               "--tls-ca-cert-file", str(certs.ca_cert),
               "--tls-auth-clients", "yes" if auth_clients else "no",
               "--save", "", "--appendonly", "no", "--dir", str(self.dir),
               "--daemonize", "no", "--loglevel", "warning"]  # fmt: skip
        log = self.dir / "redis.log"
        with log.open("wb") as out:
            self.proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                text = log.read_text(errors="replace")
                shutil.rmtree(self.dir, ignore_errors=True)
                if "Bad directive" in text or ("TLS" in text and "not supported" in text.lower()):
                    raise NoTlsBuildError(text.strip().splitlines()[-1])
                raise RuntimeError(f"redis-server (TLS) exited with {self.proc.returncode}: {text}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.02)
        raise RuntimeError("redis-server (TLS) did not listen")

    @property
    def url(self) -> str:
        return f"rediss://127.0.0.1:{self.port}/0"

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)
        shutil.rmtree(self.dir, ignore_errors=True)


needs_tls = pytest.mark.skipif(not openssl_available(), reason="the openssl CLI is missing")


def start_tls_redis(certs: CertPaths, *, auth_clients: bool) -> TlsRedis:
    try:
        return TlsRedis(certs, auth_clients=auth_clients)
    except NoTlsBuildError as exc:
        pytest.skip(f"redis-server was built without TLS: {exc}")


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> CertPaths:
    if not openssl_available():
        pytest.skip("the openssl CLI is missing")
    return make_certs(tmp_path_factory.mktemp("certs"))


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory: pytest.TempPathFactory) -> CertPaths:
    if not openssl_available():
        pytest.skip("the openssl CLI is missing")
    return make_certs(tmp_path_factory.mktemp("other-ca"), ca_cn="some other CA")


@pytest.fixture(scope="module")
def tls_redis(certs: CertPaths) -> Iterator[TlsRedis]:
    server = start_tls_redis(certs, auth_clients=False)
    yield server
    server.close()


@pytest.fixture(scope="module")
def mtls_redis(certs: CertPaths) -> Iterator[TlsRedis]:
    server = start_tls_redis(certs, auth_clients=True)
    yield server
    server.close()


def tls_settings(url: str, ca: Path, cert: Path | None = None, key: Path | None = None) -> Settings:
    return Settings(
        redis_url=url,
        redis_tls_ca_file=str(ca),
        redis_tls_cert_file=None if cert is None else str(cert),
        redis_tls_key_file=None if key is None else str(key),
        redis_socket_timeout_ms=500,
        redis_connect_timeout_ms=500,
    )


# ------------------------------------------------------------------------ TLS


@needs_tls
async def test_tls_round_trip_with_the_servers_ca(tls_redis: TlsRedis, certs: CertPaths) -> None:
    store = make_store(tls_settings(tls_redis.url, certs.ca_cert))
    assert isinstance(store, RedisStore) and store.tls
    try:
        await store.clear_namespace(NS)
        await store.clear_namespace("b" * 64)
        await _round_trip(store)
        assert (await store.stats())["tls"] is True
    finally:
        await store.close()


@needs_tls
async def test_tls_wrong_ca_is_unavailable_quickly(
    tls_redis: TlsRedis, other_ca: CertPaths
) -> None:
    store = make_store(tls_settings(tls_redis.url, other_ca.ca_cert))
    try:
        t0 = time.perf_counter()
        assert not await store.ping()  # what /readyz asks
        with pytest.raises(StoreUnavailableError, match=r"(?i)certificate"):
            await store.get_entries(NS, keys_for([[0.1, 0.1]]), CTX)
        assert time.perf_counter() - t0 < 2.0  # refused at the handshake, no hang
    finally:
        await store.close()


@needs_tls
async def test_tls_plain_client_gets_nothing(tls_redis: TlsRedis) -> None:
    """``redis://`` against a TLS port: unavailable, bounded."""
    store = RedisStore(
        tls_redis.url.replace("rediss://", "redis://"),
        socket_timeout_s=0.2,
        connect_timeout_s=0.2,
    )
    try:
        t0 = time.perf_counter()
        assert not await store.ping()
        assert time.perf_counter() - t0 < 2.0
    finally:
        await store.close()


@needs_tls
async def test_mutual_tls_needs_the_client_certificate(
    mtls_redis: TlsRedis, certs: CertPaths
) -> None:
    good = make_store(
        tls_settings(mtls_redis.url, certs.ca_cert, certs.client_cert, certs.client_key)
    )
    without = make_store(tls_settings(mtls_redis.url, certs.ca_cert))
    try:
        assert await good.ping()
        await good.put_resource("hand", "mtls", {"palm": 1})
        assert await good.get_resource("hand", "mtls") == {"palm": 1}
        t0 = time.perf_counter()
        assert not await without.ping()
        with pytest.raises(StoreUnavailableError):
            await without.get_resource("hand", "mtls")
        assert time.perf_counter() - t0 < 2.0
    finally:
        await good.close()
        await without.close()


def test_tls_files_with_a_plain_url_are_a_config_error(certs: CertPaths) -> None:
    with pytest.raises(ValueError, match="rediss://"):
        RedisStore("redis://127.0.0.1:1/0", ssl_ca_certs=str(certs.ca_cert))


# ------------------------------------------------------------------- password


@pytest.fixture(scope="module")
def password_redis() -> Iterator[tuple[int, subprocess.Popen[bytes], Path]]:
    port = free_port()
    d = Path(tempfile.mkdtemp(prefix="graspose-redis-pw-"))
    exe = shutil.which("redis-server")
    assert exe is not None
    proc = subprocess.Popen(
        [exe, "--port", str(port), "--bind", "127.0.0.1", "--requirepass", PASSWORD,
         "--save", "", "--appendonly", "no", "--dir", str(d), "--daemonize", "no",
         "--loglevel", "warning"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.monotonic() + 10
    while True:
        try:
            if resp(port, "PING", password=PASSWORD).startswith(b"+PONG"):
                break
        except OSError:
            pass
        assert time.monotonic() < deadline, "redis-server (requirepass) did not answer"
        time.sleep(0.02)
    yield port, proc, d
    proc.kill()
    proc.wait(timeout=10)
    shutil.rmtree(d, ignore_errors=True)


def pw_settings(port: int, password: str | None, url_password: str | None = None) -> Settings:
    cred = f":{url_password}@" if url_password is not None else ""
    return Settings(
        redis_url=f"redis://{cred}127.0.0.1:{port}/0",
        redis_password=None if password is None else SecretStr(password),
        redis_socket_timeout_ms=300,
        redis_connect_timeout_ms=300,
    )


async def test_password_through_settings_works(password_redis: tuple[int, object, Path]) -> None:
    port = password_redis[0]
    store = make_store(pw_settings(port, PASSWORD))
    try:
        await store.clear_namespace(NS)
        await store.clear_namespace("b" * 64)
        await _round_trip(store)
        stats = json.dumps(await store.stats())
        assert PASSWORD not in stats
    finally:
        await store.close()


@pytest.mark.parametrize(
    ("password", "url_password"),
    [(None, None), ("wrong-one", None), (None, PASSWORD + "x"), ("wrong-one", PASSWORD)],
    ids=["none", "wrong", "wrong-in-url", "explicit-wins-over-url"],
)
async def test_wrong_or_missing_password_is_unavailable_and_never_shown(
    password_redis: tuple[int, object, Path], password: str | None, url_password: str | None
) -> None:
    port = password_redis[0]
    store = make_store(pw_settings(port, password, url_password))
    assert isinstance(store, RedisStore)
    try:
        t0 = time.perf_counter()
        assert not await store.ping()
        errors: list[str] = []
        for _ in range(4):  # past the breaker's threshold: the open-circuit message too
            with pytest.raises(StoreUnavailableError) as err:
                await store.get_entries(NS, keys_for([[0.1, 0.1]]), CTX)
            errors += [str(err.value), repr(err.value), str(err.value.__cause__)]
        assert time.perf_counter() - t0 < 3.0
        stats = await store.stats()
        text = json.dumps(stats) + " ".join(errors) + store.url + repr(store.client)
        for secret in {PASSWORD, PASSWORD + "x", "wrong-one"}:
            assert secret not in text
        assert stats["reachable"] is False
    finally:
        await store.close()


def test_urls_are_redacted() -> None:
    assert redact_url("redis://:s3cr3t@host:6379/0") == "redis://:***@host:6379/0"
    assert redact_url("rediss://user:s3cr3t@h:1/0 and redis://h:2") == (
        "rediss://user:***@h:1/0 and redis://h:2"
    )
    assert redact_url("redis://user@h:1") == "redis://user@h:1"
    store = RedisStore("redis://:s3cr3t@127.0.0.1:1/0")
    assert "s3cr3t" not in store.url


def test_object_space_client_takes_the_settings_password_over_the_urls(
    password_redis: tuple[int, object, Path],
) -> None:
    """As the store: the explicit password wins over a (stale) one in the URL."""
    from graspose.app.stores import redis_options

    port = password_redis[0]
    settings = pw_settings(port, PASSWORD, url_password="stale-" + PASSWORD)
    client = redis_options(settings).client(settings.redis_url or "")
    try:
        assert client.ping()
    finally:
        client.close()
