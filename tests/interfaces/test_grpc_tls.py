"""gRPC over TLS (server certificate) and mutual TLS (client certificates), real handshakes."""

from __future__ import annotations

import sys
from collections.abc import AsyncIterator
from pathlib import Path

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from graspose.app.settings import Settings
from graspose.grpc import attach_to_app
from graspose.grpc.server import server_credentials
from graspose.rest import create_app
from support.service_fixtures import POSES, SQUARE, pose_request
from support.tls_certs import CertPaths, make_certs, openssl_available

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

from graspose_client import AsyncGrpcClient, GrasposeClientError, RetryPolicy  # noqa: E402

pytestmark = [
    pytest.mark.anyio,
    pytest.mark.skipif(not openssl_available(), reason="the openssl CLI is not installed"),
]
NO_RETRY = RetryPolicy(attempts=1)


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> CertPaths:
    return make_certs(tmp_path_factory.mktemp("grpc-tls"))


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory: pytest.TempPathFactory) -> CertPaths:
    return make_certs(tmp_path_factory.mktemp("grpc-tls-other"))


async def _serve(settings: Settings) -> AsyncIterator[int]:
    app = create_app(settings, warm_pool=False)
    attach_to_app(app, settings)
    async with app.router.lifespan_context(app):
        yield app.state.grpc_port


@pytest.fixture(scope="module")
async def tls_port(certs: CertPaths) -> AsyncIterator[int]:
    settings = Settings(
        grpc_port=0,
        grpc_tls_cert_file=str(certs.server_cert),
        grpc_tls_key_file=str(certs.server_key),
    )
    async for port in _serve(settings):
        yield port


@pytest.fixture(scope="module")
async def mtls_port(certs: CertPaths) -> AsyncIterator[int]:
    settings = Settings(
        grpc_port=0,
        grpc_tls_cert_file=str(certs.server_cert),
        grpc_tls_key_file=str(certs.server_key),
        grpc_tls_client_ca_file=str(certs.ca_cert),
    )
    async for port in _serve(settings):
        yield port


async def test_tls_client_trusting_the_ca_is_answered(tls_port: int, certs: CertPaths) -> None:
    # a search budget this test does not measure (the server's first solve on a loaded CI
    # machine once took more than the default 1000 ms)
    body = pose_request(SQUARE, POSES[0], options={"mode": "exact", "deadline_ms": 15_000.0})
    target = f"localhost:{tls_port}"
    async with AsyncGrpcClient(target, ca_file=str(certs.ca_cert), deadline_s=20.0) as client:
        answer = await client.poses(body)
    assert answer["candidates"] and answer["source"] == "solver"
    # Health over the same TLS port.
    creds = grpc.ssl_channel_credentials(root_certificates=certs.ca_cert.read_bytes())
    async with grpc.aio.secure_channel(target, creds) as channel:
        stub = health_pb2_grpc.HealthStub(channel)
        reply = await stub.Check(health_pb2.HealthCheckRequest(service=""), timeout=5)
        assert reply.status == health_pb2.HealthCheckResponse.SERVING


async def test_tls_refuses_plaintext_and_untrusted_clients(
    tls_port: int, other_ca: CertPaths
) -> None:
    body = pose_request(SQUARE, POSES[0], options={"mode": "exact", "deadline_ms": 15_000.0})
    target = f"localhost:{tls_port}"
    async with AsyncGrpcClient(target, deadline_s=3.0, retry=NO_RETRY) as plaintext:
        with pytest.raises(GrasposeClientError) as info:
            await plaintext.poses(body)
        assert info.value.code == "UNAVAILABLE"
    wrong = AsyncGrpcClient(target, ca_file=str(other_ca.ca_cert), deadline_s=3.0, retry=NO_RETRY)
    async with wrong:
        with pytest.raises(GrasposeClientError) as info:
            await wrong.poses(body)
        assert info.value.code == "UNAVAILABLE"


async def test_mutual_tls_needs_a_client_certificate(
    mtls_port: int, certs: CertPaths, other_ca: CertPaths
) -> None:
    body = pose_request(SQUARE, POSES[1], options={"mode": "exact", "deadline_ms": 15_000.0})
    target = f"localhost:{mtls_port}"
    ca = str(certs.ca_cert)
    async with AsyncGrpcClient(target, ca_file=ca, deadline_s=3.0, retry=NO_RETRY) as anonymous:
        with pytest.raises(GrasposeClientError) as info:
            await anonymous.poses(body)
        assert info.value.code == "UNAVAILABLE"
    stranger = AsyncGrpcClient(
        target,
        ca_file=ca,
        cert_file=str(other_ca.client_cert),
        key_file=str(other_ca.client_key),
        deadline_s=3.0,
        retry=NO_RETRY,
    )
    async with stranger:
        with pytest.raises(GrasposeClientError):
            await stranger.poses(body)
    member = AsyncGrpcClient(
        target,
        ca_file=ca,
        cert_file=str(certs.client_cert),
        key_file=str(certs.client_key),
        deadline_s=20.0,
    )
    async with member:
        assert (await member.poses(body))["candidates"]


def test_bad_tls_settings_are_clear(tmp_path: Path, certs: CertPaths) -> None:
    with pytest.raises(ValueError, match="both grpc_tls_cert_file and grpc_tls_key_file"):
        Settings(grpc_tls_cert_file=str(certs.server_cert))
    with pytest.raises(ValueError, match="client_ca_file needs"):
        Settings(grpc_tls_client_ca_file=str(certs.ca_cert))
    missing = Settings(
        grpc_tls_cert_file=str(tmp_path / "nope.pem"), grpc_tls_key_file=str(certs.server_key)
    )
    with pytest.raises(ValueError, match="cannot read the certificate chain"):
        server_credentials(missing)
    junk = tmp_path / "junk.pem"
    junk.write_text("not a certificate")
    with pytest.raises(ValueError, match="is not a PEM file"):
        server_credentials(
            Settings(grpc_tls_cert_file=str(certs.server_cert), grpc_tls_key_file=str(junk))
        )
    assert server_credentials(Settings()) is None
