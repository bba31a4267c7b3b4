"""The gRPC server: ``create_server(address, service) -> (server, port)`` and REST's sidecar.

A ``grpc.aio`` server on the running event loop, with the pose and calibration services,
``grpc.health.v1`` health and server reflection, and deliberate message-size and keepalive
limits (:func:`server_options`).  :func:`attach_to_app` runs one beside the REST app on the same
event loop and the same :class:`~graspose.app.service.PoseService` (what
``graspose serve --grpc-port`` does): it starts after the app's startup and stops, draining
in-flight calls and streams for ``grpc_grace_s``, before the app's shutdown closes the pool.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from graspose.app.service import PoseService
from graspose.app.settings import Settings
from graspose.grpc.gen import calibration_pb2, poses_pb2
from graspose.grpc.servicers import CalibrationServicer, PoseServicer, tolerant

log = logging.getLogger("graspose.grpc")

POSE_SERVICE = poses_pb2.DESCRIPTOR.services_by_name["PoseService"].full_name
CALIBRATION_SERVICE = calibration_pb2.DESCRIPTOR.services_by_name["CalibrationService"].full_name
SERVICES = (POSE_SERVICE, CALIBRATION_SERVICE)


def server_options(settings: Settings) -> list[tuple[str, int]]:
    """Channel arguments of the server, each chosen (not left to the library's defaults)."""
    ms = 1000.0
    return [
        ("grpc.max_receive_message_length", settings.grpc_max_message_bytes),
        ("grpc.max_send_message_length", settings.grpc_max_message_bytes),
        # Ping idle clients so dead connections (a robot cell powered off) are noticed.
        ("grpc.keepalive_time_ms", int(settings.grpc_keepalive_time_s * ms)),
        ("grpc.keepalive_timeout_ms", int(settings.grpc_keepalive_timeout_s * ms)),
        ("grpc.keepalive_permit_without_calls", 1),
        # Clients may ping (also without calls), but not more often than this.
        ("grpc.http2.min_ping_interval_without_data_ms", int(settings.grpc_min_client_ping_s * ms)),
        ("grpc.http2.max_ping_strikes", 2),
        ("grpc.http2.max_pings_without_data", 0),
        ("grpc.so_reuseport", 0),
    ]


def _read_pem(path: str, what: str) -> bytes:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"gRPC TLS: cannot read the {what} {path!r}: {exc.strerror}") from None
    if b"-----BEGIN " not in data:
        raise ValueError(f"gRPC TLS: the {what} {path!r} is not a PEM file")
    return data


def server_credentials(settings: Settings) -> Any | None:
    """TLS credentials from the settings' PEM files; ``None``: plaintext.

    With ``grpc_tls_client_ca_file`` clients must present a certificate that CA signed.

    Raises
    ------
    ValueError
        A file is missing, unreadable or not PEM.  (Which files go together is the settings'
        own check: both certificate and key or neither, a client CA only with them.)
    """
    cert, key = settings.grpc_tls_cert_file, settings.grpc_tls_key_file
    client_ca = settings.grpc_tls_client_ca_file
    if cert is None or key is None:
        return None
    chain = _read_pem(cert, "certificate chain")
    private_key = _read_pem(key, "private key")
    roots = None if client_ca is None else _read_pem(client_ca, "client CA")
    return grpc.ssl_server_credentials(
        [(private_key, chain)], root_certificates=roots, require_client_auth=roots is not None
    )


class GrpcServer:
    """A started-or-not ``grpc.aio`` server with its health servicer."""

    def __init__(self, server: Any, port: int, health_servicer: Any) -> None:
        self.server = server
        self.port = port
        self.health = health_servicer

    async def start(self) -> None:
        await self.server.start()

    async def stop(self, grace_s: float) -> None:
        """Report NOT_SERVING, refuse new calls, let running ones finish for ``grace_s``."""
        await self.health.enter_graceful_shutdown()
        await self.server.stop(grace_s)


def add_services(server: Any, poses: PoseServicer, calibration: CalibrationServicer) -> None:
    """Register both services, as the generated ``add_*_to_server`` do, but with tolerant
    request deserializers: a message that does not parse reaches the servicer, which answers
    ``INVALID_ARGUMENT`` (grpcio's own deserializer failing would answer ``UNKNOWN``)."""
    unary, stream = grpc.unary_unary_rpc_method_handler, grpc.stream_stream_rpc_method_handler
    services = {
        POSE_SERVICE: {
            "SolvePoses": unary(
                poses.SolvePoses,
                request_deserializer=tolerant(poses_pb2.PoseRequest.FromString),
                response_serializer=poses_pb2.PoseResponse.SerializeToString,
            ),
        },
        CALIBRATION_SERVICE: {
            "Calibrate": unary(
                calibration.Calibrate,
                request_deserializer=tolerant(calibration_pb2.CalibrationRequest.FromString),
                response_serializer=calibration_pb2.CalibrationResult.SerializeToString,
            ),
            "FitOrientation": unary(
                calibration.FitOrientation,
                request_deserializer=tolerant(calibration_pb2.OrientationRequest.FromString),
                response_serializer=calibration_pb2.OrientationResult.SerializeToString,
            ),
            "StreamCalibration": stream(
                calibration.StreamCalibration,
                request_deserializer=tolerant(calibration_pb2.CalibrationStreamRequest.FromString),
                response_serializer=calibration_pb2.CalibrationEstimate.SerializeToString,
            ),
        },
    }
    for name, methods in services.items():
        server.add_generic_rpc_handlers((grpc.method_handlers_generic_handler(name, methods),))
        server.add_registered_method_handlers(name, methods)


def create_server(
    address: str, service: PoseService, settings: Settings | None = None
) -> tuple[GrpcServer, int]:
    """A gRPC server (not started) bound to ``address`` (``host:0``: a free port) and its port.

    Call it with the event loop running; ``await server.start()``, later
    ``await server.stop(grace_s)``.  TLS when the settings name a certificate and key
    (:func:`server_credentials`).
    """
    settings = settings or service.settings
    credentials = server_credentials(settings)
    server = grpc.aio.server(
        options=server_options(settings),
        maximum_concurrent_rpcs=settings.grpc_max_concurrent_rpcs,
    )
    add_services(server, PoseServicer(service), CalibrationServicer(service))
    health_servicer = health.aio.HealthServicer()
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    reflection.enable_server_reflection(
        (*SERVICES, health.SERVICE_NAME, reflection.SERVICE_NAME), server
    )
    if credentials is None:
        port = server.add_insecure_port(address)
    else:
        port = server.add_secure_port(address, credentials)
    if port == 0:
        raise OSError(f"cannot bind the gRPC server to {address}")
    wrapped = GrpcServer(server, port, health_servicer)
    return wrapped, port


async def set_serving(server: GrpcServer) -> None:
    """Mark the whole server and each service SERVING."""
    for name in ("", *SERVICES):
        await server.health.set(name, health_pb2.HealthCheckResponse.SERVING)


class GrpcSidecar:
    """A gRPC server run inside the REST app's lifespan (see :func:`attach_to_app`).

    ``begin_drain`` (``graspose serve`` calls it the moment uvicorn starts shutting down)
    reports NOT_SERVING, sends GOAWAY and stops accepting calls while running calls and
    streams go on for ``grpc_grace_s``; the lifespan's shutdown waits for that drain before
    the app closes the solver pool.  Both drains thus run at once: the longest shutdown is
    ``max(shutdown_grace_s, grpc_grace_s)`` plus closing the pool, not their sum.
    """

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.server: GrpcServer | None = None
        self._drain: asyncio.Task[None] | None = None

    def begin_drain(self) -> None:
        if self.server is not None and self._drain is None:
            log.info("gRPC draining (grace %.1f s)", self.settings.grpc_grace_s)
            self._drain = asyncio.get_running_loop().create_task(
                self.server.stop(self.settings.grpc_grace_s)
            )

    async def finish(self) -> None:
        self.begin_drain()
        if self._drain is not None:
            await self._drain


def attach_to_app(app: Any, settings: Settings) -> GrpcSidecar:
    """Run a gRPC server on ``settings.grpc_port`` inside the REST app's lifespan.

    The port actually bound is ``app.state.grpc_port`` once the app has started.
    """
    inner = app.router.lifespan_context
    sidecar = GrpcSidecar(settings)

    @asynccontextmanager
    async def lifespan(a: Any) -> AsyncIterator[Any]:
        async with inner(a) as state:
            address = f"{settings.host}:{settings.grpc_port}"
            server, port = create_server(address, a.state.service, settings)
            await server.start()
            await set_serving(server)
            a.state.grpc_port = port
            sidecar.server = server
            tls = "TLS" if settings.grpc_tls_cert_file else "plaintext"
            log.info("gRPC (%s) listening on %s:%d", tls, settings.host, port)
            try:
                yield state
            finally:
                await sidecar.finish()
                log.info("gRPC stopped")

    app.router.lifespan_context = lifespan
    return sidecar
