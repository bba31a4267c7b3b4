"""``graspose serve`` and ``graspose bench service``.

``add_service_commands(subparsers)`` adds both to the main CLI; each sets
``func`` (``args -> int`` exit code).  ``python -m graspose.serve_cli serve ...``
works on its own too.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import socket
import sys
import threading
from collections.abc import Iterator, Sequence
from types import FrameType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from graspose.app.settings import Settings
    from graspose.grpc.server import GrpcSidecar

HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM)
log = logging.getLogger("graspose.serve")


def _settings_from_args(args: argparse.Namespace) -> Settings:
    from graspose.app.settings import Settings
    from memory_store.redis_store import url_passwords

    url = getattr(args, "redis_url", None)
    if url is not None and url_passwords(url):
        # Secrets only from the environment: a flag shows in `ps` and in shell histories.
        raise SystemExit(
            "graspose serve: --redis-url must not carry a password; give it as "
            "GRASPOSE_REDIS_PASSWORD (or the whole URL as GRASPOSE_REDIS_URL)"
        )
    overrides: dict[str, Any] = {}
    for name in ("host", "port", "grpc_port", "redis_url", "workers", "log_level"):
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = value
    if getattr(args, "embedded", False):
        overrides["redis_url"] = None
    # Explicit flags win over GRASPOSE_* environment variables.
    return Settings(**overrides)


def _graceful_server_class() -> type[Any]:
    import uvicorn

    class GracefulServer(uvicorn.Server):
        """uvicorn's server, with a gRPC drain that starts with REST's and a clean SIGTERM exit.

        uvicorn (>= 0.29) re-raises the signal that stopped it once it has shut down, so a
        drained server dies of SIGTERM (exit status -15 / 143).  Here a SIGTERM that led to a
        complete graceful shutdown ends the process with status 0; SIGINT keeps uvicorn's
        behaviour (KeyboardInterrupt).
        """

        sidecar: GrpcSidecar | None = None
        signals: list[int]

        def handle_exit(self, sig: int, frame: FrameType | None) -> None:
            self.signals.append(sig)
            super().handle_exit(sig, frame)

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            self.signals = []
            original = {s: signal.signal(s, self.handle_exit) for s in HANDLED_SIGNALS}
            try:
                yield
            finally:
                for s, handler in original.items():
                    signal.signal(s, handler)
            if signal.SIGINT in self.signals:
                signal.raise_signal(signal.SIGINT)

        async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
            if self.sidecar is not None:
                self.sidecar.begin_drain()
            await super().shutdown(sockets)

    return GracefulServer


def run_serve(args: argparse.Namespace) -> int:
    """Serve until SIGTERM / SIGINT, then drain (see ``docs/operations.md``).

    On SIGTERM: REST stops accepting (the listening socket closes, idle keep-alive
    connections close), in-flight requests get ``shutdown_grace_s`` to finish (then they are
    cancelled); gRPC, at the same moment, refuses new calls and gives running calls and
    streams ``grpc_grace_s``; then the lifespan's shutdown waits for the gRPC drain and
    closes the solver pool and the store.
    """
    import uvicorn

    from graspose.app.settings import unknown_environment
    from graspose.rest.app import create_app

    settings = _settings_from_args(args)
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s %(message)s"
    )
    for message in unknown_environment(os.environ):
        log.warning(message)
    warning = open_binding_warning(settings.host, settings.api_keys is not None)
    if warning:
        log.warning(warning)
    app = create_app(settings)
    server_class = _graceful_server_class()
    sidecar = None
    if settings.grpc_port is not None:
        from graspose.grpc import attach_to_app

        sidecar = attach_to_app(app, settings)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        access_log=settings.access_log,
        lifespan="on",
        # annotated ``int | None``, used as ``asyncio.timeout(delay)``: fractions work
        timeout_graceful_shutdown=settings.shutdown_grace_s,  # type: ignore[arg-type]
    )
    server = server_class(config)
    server.sidecar = sidecar
    try:
        server.run()
    except KeyboardInterrupt:
        return 130
    if not server.started:
        return 3  # uvicorn's STARTUP_FAILURE
    return 0


def open_binding_warning(host: str, has_api_keys: bool) -> str | None:
    """What to say when the service listens beyond this machine without API keys."""
    if has_api_keys or host in ("127.0.0.1", "::1", "localhost"):
        return None
    return (
        f"listening on {host} with no API keys: anyone who can reach this port can use the "
        "service and its registry; set GRASPOSE_API_KEYS (docs/security.md), or bind to "
        "127.0.0.1"
    )


def run_bench_service(args: argparse.Namespace) -> int:
    from graspose.cli import bench_module

    bench_main = bench_module("service").main

    argv: list[str] = []
    if args.quick:
        argv.append("--quick")
    if args.out is not None:
        argv += ["--out", args.out]
    if args.no_redis:
        argv.append("--no-redis")
    if args.no_pinned:
        argv.append("--no-pinned")
    return int(bench_main(argv))


def _add_serve(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve",
        help="run the REST (and gRPC) service",
        description=(
            "Run the REST service, and the gRPC service beside it with --grpc-port. "
            "Every flag is also a GRASPOSE_* environment variable."
        ),
    )
    p.add_argument(
        "--host",
        default=None,
        help="bind address (GRASPOSE_HOST, default 127.0.0.1: this machine only; 0.0.0.0 "
        "listens on every interface and warns when no API keys are set)",
    )
    p.add_argument("--port", type=int, default=None, help="REST port (GRASPOSE_PORT, 8080)")
    p.add_argument(
        "--grpc-port",
        type=int,
        default=None,
        help="also serve gRPC on this port, same host (GRASPOSE_GRPC_PORT; absent: no gRPC)",
    )
    p.add_argument(
        "--redis-url",
        default=None,
        help="Redis URL of the shared memory (GRASPOSE_REDIS_URL); absent: embedded store",
    )
    p.add_argument(
        "--embedded", action="store_true", help="use the embedded store even if GRASPOSE_REDIS_URL"
    )
    p.add_argument("--workers", type=int, default=None, help="solver processes (GRASPOSE_WORKERS)")
    p.add_argument("--log-level", default=None, help="GRASPOSE_LOG_LEVEL (info)")
    p.set_defaults(func=run_serve)


def _add_bench_service(parent: Any) -> None:
    p = parent.add_parser("service", help="benchmark the REST service and its memory")
    p.add_argument("--quick", action="store_true", help="a short run")
    p.add_argument("--out", default=None, help="results folder (bench/results)")
    p.add_argument("--no-redis", action="store_true", help="skip the Redis store")
    p.add_argument(
        "--no-pinned",
        action="store_true",
        help="skip the hit rates with the load generator on the other core (wrk, gRPC)",
    )
    p.set_defaults(func=run_bench_service)


def add_service_commands(subparsers: Any, bench_subparsers: Any | None = None) -> None:
    """Add ``serve`` and ``bench service``.

    If the main CLI already has a ``bench`` command, pass its sub-parsers as
    ``bench_subparsers`` and ``service`` is added there; otherwise a ``bench``
    command holding ``service`` is created.
    """
    _add_serve(subparsers)
    if bench_subparsers is None:
        bench = subparsers.add_parser("bench", help="benchmarks")
        bench_subparsers = bench.add_subparsers(dest="bench_command", required=True)
    _add_bench_service(bench_subparsers)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="graspose")
    sub = parser.add_subparsers(dest="command", required=True)
    add_service_commands(sub)
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
