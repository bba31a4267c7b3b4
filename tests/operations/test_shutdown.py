"""Graceful shutdown of ``graspose serve --grpc-port`` (a real subprocess, real signals).

On SIGTERM: both listeners close at once, in-flight REST requests and gRPC calls / streams
finish within their grace, then the process exits 0; past the grace, what is still running is
cancelled and the process exits anyway.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import grpc
import httpx
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from graspose.core.calibration.wrench_sim import simulate_wrenches
from support.ports import free_ports, wait_http

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

from graspose_client import AsyncGrpcClient, GrasposeClientError  # noqa: E402

pytestmark = [pytest.mark.anyio, pytest.mark.serial]  # wall-clock bounds: run alone
EXAMPLES = ROOT / "examples"


def slow_request() -> dict[str, Any]:
    """An exact request that takes ~3 s of solver time on this machine (2-core x86_64).

    The four-link hand's nonagon example with ten more parts, every face, a declared noise
    of 0.015 rad (the compiled kernels made the noiseless request 0.36 s) and a large
    deadline: slow enough that the checks made while it runs (0.3 s in, then a refused
    connection) still find it running on a machine twice as fast, and well inside the 10 s
    grace on one three times slower.
    """
    body: dict[str, Any] = json.loads(
        (EXAMPLES / "requests" / "two_finger_four_link__nonagon.json").read_text()
    )
    names = ("nonagon", "notched", "pentagon", "square", "wedge") * 2
    for i, name in enumerate(names):
        part = json.loads((EXAMPLES / "objects" / f"{name}.json").read_text())
        body["objects"].append({**part, "id": f"extra{i}"})
    body["options"] = {"mode": "exact", "faces": "all", "deadline_ms": 30000, "joint_noise": 0.015}
    return body


class Serve:
    """``python -m graspose.serve_cli serve --embedded --grpc-port`` with its own log file."""

    def __init__(self, log: Path, grace_s: float, grpc_grace_s: float) -> None:
        self.port, self.grpc_port = free_ports(2)
        self.url = f"http://127.0.0.1:{self.port}"
        self.target = f"127.0.0.1:{self.grpc_port}"
        self.log = log
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPOSE_")}
        env.update(
            GRASPOSE_SHUTDOWN_GRACE_S=str(grace_s),
            GRASPOSE_GRPC_GRACE_S=str(grpc_grace_s),
        )
        self._log = log.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "graspose.serve_cli", "serve", "--embedded",
             "--port", str(self.port), "--grpc-port", str(self.grpc_port), "--log-level", "info"],
            env=env, cwd=ROOT, stdout=self._log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        self.sigterm_at: float | None = None

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        wait_http(self.url + "/readyz", timeout_s, self.proc, self.log.read_text)

    def terminate(self) -> None:
        self.sigterm_at = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)

    async def wait_exit(self, timeout_s: float) -> tuple[int, float]:
        """(exit status, seconds from SIGTERM to exit)."""
        code = await asyncio.to_thread(self.proc.wait, timeout_s)
        assert self.sigterm_at is not None
        return code, time.monotonic() - self.sigterm_at

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._log.close()


@pytest.fixture()
def serve(tmp_path: Path) -> Iterator[Serve]:
    server = Serve(tmp_path / "serve.log", grace_s=10.0, grpc_grace_s=10.0)
    try:
        server.wait_ready()
        yield server
    finally:
        server.close()


def refused(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1.0):
            return False
    except ConnectionRefusedError:
        return True


async def wait_until(predicate: Any, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, "timed out"
        await asyncio.sleep(0.02)


async def test_in_flight_rest_request_is_answered_and_new_connections_are_refused(
    serve: Serve,
) -> None:
    body = slow_request()
    async with httpx.AsyncClient(base_url=serve.url, timeout=60.0) as client:
        pending = asyncio.create_task(client.post("/v1/poses", json=body))
        await asyncio.sleep(0.3)  # the request is in the solver now (it takes ~3 s)
        assert not pending.done()
        serve.terminate()
        # (c) both listeners are closed while the request is still running
        await wait_until(lambda: refused(serve.port) and refused(serve.grpc_port), 5.0)
        assert not pending.done(), "the slow request should still be running"
        response = await pending
    answered_after = time.monotonic() - (serve.sigterm_at or 0.0)
    assert response.status_code == 200, response.text
    assert response.json()["complete"] and response.json()["candidates"]
    code, exited_after = await serve.wait_exit(15.0)
    assert code == 0, serve.log.read_text()
    assert exited_after >= answered_after > 0
    assert exited_after < 10.0 + 3.0  # within the grace (and well before it here)


async def test_open_calibration_stream_finishes_and_new_grpc_calls_are_refused(
    serve: Serve,
) -> None:
    request, _ = simulate_wrenches(3, 12, seed=11)
    gate = asyncio.Event()

    async def samples() -> AsyncIterator[dict[str, Any]]:
        for i, s in enumerate(request["samples"]):
            if i == 4:
                await gate.wait()  # the rest are sent after SIGTERM
            yield s

    got: list[dict[str, Any]] = []
    async with AsyncGrpcClient(serve.target, deadline_s=20.0) as client:

        async def consume() -> None:
            async for estimate in client.stream_calibration(samples(), every=4):
                got.append(estimate)

        stream = asyncio.create_task(consume())
        await wait_until(lambda: len(got) == 1)
        serve.terminate()
        await wait_until(lambda: refused(serve.grpc_port) and refused(serve.port), 5.0)
        # a new call from a new channel: refused, as UNAVAILABLE (a client fails over)
        async with AsyncGrpcClient(serve.target, deadline_s=3.0) as fresh:
            with pytest.raises(GrasposeClientError) as err:
                _ = [e async for e in fresh.stream_calibration(request["samples"][:4])]
        assert err.value.code == "UNAVAILABLE"
        # a new call on the stream's own (still open) connection: refused too
        health = health_pb2_grpc.HealthStub(client.channel)
        with pytest.raises(grpc.aio.AioRpcError) as rpc_err:
            await health.Check(health_pb2.HealthCheckRequest(), timeout=3.0)
        assert rpc_err.value.code() == grpc.StatusCode.UNAVAILABLE
        assert not stream.done()
        gate.set()
        await asyncio.wait_for(stream, 10.0)
    assert [(e["samples_seen"], e["final"]) for e in got] == [
        (4, False), (8, False), (12, False), (12, True)
    ]  # fmt: skip
    assert got[-1]["result"]["n_samples"] == 12
    code, exited_after = await serve.wait_exit(15.0)
    assert code == 0, serve.log.read_text()
    assert exited_after < 10.0 + 3.0


async def test_grace_expiry_bounds_the_exit(tmp_path: Path) -> None:
    """A REST upload that never completes and a stream that never half-closes."""
    grace = 1.5
    serve = Serve(tmp_path / "serve.log", grace_s=grace, grpc_grace_s=grace)
    try:
        serve.wait_ready()
        request, _ = simulate_wrenches(3, 8, seed=12)
        forever = asyncio.Event()

        async def samples() -> AsyncIterator[dict[str, Any]]:
            for s in request["samples"][:4]:
                yield s
            await forever.wait()

        got: list[dict[str, Any]] = []
        stream_error: list[str] = []
        async with AsyncGrpcClient(serve.target, deadline_s=None) as client:

            async def consume() -> None:
                try:
                    async for estimate in client.stream_calibration(samples(), every=4):
                        got.append(estimate)
                except GrasposeClientError as exc:
                    stream_error.append(exc.code or "")

            stream = asyncio.create_task(consume())
            await wait_until(lambda: len(got) == 1)
            # a request whose body never arrives in full
            reader, writer = await asyncio.open_connection("127.0.0.1", serve.port)
            writer.write(
                b"POST /v1/poses HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n"
                b'content-length: 100000\r\n\r\n{"hand": '
            )
            await writer.drain()
            await asyncio.sleep(0.3)
            serve.terminate()
            code, exited_after = await serve.wait_exit(grace + 10.0)
            await asyncio.wait_for(stream, 5.0)
            tail = await asyncio.wait_for(reader.read(), 5.0)  # the server closed it
            writer.close()
        assert code == 0, serve.log.read_text()
        assert grace * 0.9 <= exited_after < grace + 3.0, exited_after
        assert stream_error == ["UNAVAILABLE"], "the endless stream is cut (the client may retry)"
        assert b"200 OK" not in tail
        log = serve.log.read_text()
        assert "timeout graceful shutdown exceeded" in log
    finally:
        serve.close()
