"""graspose_client (clients/python) against a live ``graspose serve --grpc-port`` process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import grpc
import httpx
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from graspose.core.calibration.wrench_sim import simulate_wrenches
from graspose.wire_json import calibrate_dict
from support.ports import free_port, free_ports
from support.service_fixtures import HAND, POSES, SQUARE, WEDGE, pose_request, without_timing

ROOT = Path(__file__).resolve().parents[2]
CLIENT = ROOT / "clients" / "python"
sys.path.insert(0, str(CLIENT))

from graspose_client import (  # noqa: E402
    NO_RETRY,
    AsyncGrpcClient,
    AsyncRestClient,
    DeadlineExceededError,
    GrasposeClientError,
    GrpcClient,
    RestClient,
    RetryPolicy,
    mesh_object,
    summary,
)

ERRORS = np.array([[0.1, -0.05, 0.0], [0.02, 0.08, -0.03], [-0.06, 0.01, 0.04]])


@dataclass
class Live:
    rest_url: str
    grpc_target: str
    proc: subprocess.Popen[str]


def _wait_ready(rest_url: str, grpc_target: str, proc: subprocess.Popen[str]) -> None:
    end = time.monotonic() + 30.0
    while time.monotonic() < end:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else "server exited"
        try:
            if httpx.get(rest_url + "/healthz", timeout=0.5).status_code == 200:
                with grpc.insecure_channel(grpc_target) as ch:
                    stub = health_pb2_grpc.HealthStub(ch)
                    answer = stub.Check(health_pb2.HealthCheckRequest(), timeout=1.0)
                    if answer.status == health_pb2.HealthCheckResponse.SERVING:
                        return
        except (httpx.HTTPError, grpc.RpcError):
            pass
        time.sleep(0.1)
    raise AssertionError("the server did not become ready")


@pytest.fixture(scope="module")
def live() -> Iterator[Live]:
    port, grpc_port = free_ports(2)
    env = {**os.environ, "GRASPOSE_REDIS_URL": "", "PYTHONUNBUFFERED": "1"}
    env.pop("GRASPOSE_REDIS_URL")
    proc = subprocess.Popen(
        [sys.executable, "-m", "graspose.serve_cli", "serve", "--embedded", "--port", str(port),
         "--grpc-port", str(grpc_port), "--log-level", "info"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    live = Live(f"http://127.0.0.1:{port}", f"127.0.0.1:{grpc_port}", proc)
    try:
        _wait_ready(live.rest_url, live.grpc_target, proc)
        yield live
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_rest_and_grpc_sync_clients(live: Live) -> None:
    with RestClient(live.rest_url) as rest, GrpcClient(live.grpc_target) as rpc:
        assert rest.ready()
        assert rest.put_hand("c-hand", HAND)["fingerprint"]
        assert rest.put_object("c-square", SQUARE["vertices"])["id"] == "c-square"
        full = pose_request(SQUARE, POSES[1])
        body = {k: full[k] for k in ("joint_angles", "torque_flags")}
        body |= {"hand_id": "c-hand", "object_ids": ["c-square"], "options": {"mode": "memory"}}
        first = rest.poses(body)
        via_grpc, via_rest = rpc.poses(body), rest.poses(body)
        assert via_grpc["source"] == via_rest["source"] == "memory"
        assert without_timing(via_grpc) == without_timing(via_rest)
        assert via_grpc["candidates"] == first["candidates"]

        request, truth = simulate_wrenches(3, 20, tip_errors=ERRORS, weight_known=False, seed=9)
        assert rpc.calibrate(request) == rest.calibrate(request)
        got = np.array([c["rotation_vector"] for c in rest.calibrate(request)["corrections"]])
        np.testing.assert_allclose(got, truth.gauged_corrections, atol=1e-6)
        normals = {
            "measured_normals": [[1.0, 0.05, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            "model_normals": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        }
        assert rpc.orient(normals) == rest.orient(normals)


def test_a_mesh_part_registered_and_sent_inline_answers_alike(live: Live) -> None:
    import json

    request = json.loads((ROOT / "examples/meshes/requests/thumb_finger__wedge.json").read_text())
    truth = json.loads(
        (ROOT / "examples/meshes/requests/thumb_finger__wedge.truth.json").read_text()
    )
    wedge = ROOT / "examples" / "meshes" / "wedge.stl"
    with RestClient(live.rest_url) as rest, GrpcClient(live.grpc_target) as rpc:
        registered = rest.put_mesh("c-wedge", wedge)
        assert len(registered["stable_faces"]) == 5
        reading = {k: request[k] for k in ("hand", "joint_angles", "torque_flags")}
        by_id = rest.poses({**reading, "object_ids": ["c-wedge"]})
        inline = rpc.poses({**reading, "objects": [mesh_object("c-wedge", wedge)]})
        assert [c["face"] for c in by_id["candidates"]] == [c["face"] for c in inline["candidates"]]
        best = by_id["candidates"][0]
        assert best["object_id"] == "c-wedge" and best["face"] == truth["face"]
        assert best["pose3d"]["position"] == pytest.approx(truth["pose3d"]["position"], abs=1e-9)
        assert f"on stable face {truth['face']}" in summary(by_id)
        with pytest.raises(ValueError, match="file_format"):
            mesh_object("x", wedge.read_bytes())


def test_errors_carry_the_field(live: Live) -> None:
    with RestClient(live.rest_url) as rest, GrpcClient(live.grpc_target) as rpc:
        bad = pose_request(WEDGE, POSES[0])
        bad["torque_flags"] = [[True], [True, True]]
        with pytest.raises(GrasposeClientError) as rerr:
            rest.poses(bad)
        with pytest.raises(GrasposeClientError) as gerr:
            rpc.poses(bad)
        assert rerr.value.status == 422 and gerr.value.code == "INVALID_ARGUMENT"
        assert rerr.value.field == gerr.value.field == "torque_flags[0]"
        assert not rerr.value.retryable
        with pytest.raises(GrasposeClientError) as rerr:
            rest.get_hand("nobody")
        assert rerr.value.status == 404
        with pytest.raises(DeadlineExceededError):
            rpc.poses(pose_request(SQUARE, (0.002, 0.05, 0.4)), deadline_s=0.0005)


def test_stream_calibration_sync(live: Live) -> None:
    request, _ = simulate_wrenches(3, 23, tip_errors=ERRORS, noise=0.01, weight_known=False)
    samples = request["samples"]
    with GrpcClient(live.grpc_target) as rpc:
        got = list(rpc.stream_calibration(iter(samples), {"method": "iterated"}, every=10))
        assert [(e["samples_seen"], e["final"]) for e in got] == [
            (10, False), (20, False), (23, True),
        ]  # fmt: skip
        want = calibrate_dict({"samples": samples, "method": "iterated"})
        np.testing.assert_allclose(
            [c["rotation_vector"] for c in got[-1]["result"]["corrections"]],
            [c["rotation_vector"] for c in want["corrections"]],
            atol=1e-6,
        )
        # leaving the loop early cancels the stream; the server goes on serving
        for est in rpc.stream_calibration(iter(samples), every=5):
            assert est["samples_seen"] == 5
            break
        bad = [*samples[:3], {"forces": [[0.0, 0.0, 1.0]]}]
        with pytest.raises(GrasposeClientError) as err:
            list(rpc.stream_calibration(iter(bad)))
        assert (err.value.code, err.value.field) == ("INVALID_ARGUMENT", "samples[3].forces")
        assert rpc.calibrate({"samples": samples})["converged"]


@pytest.mark.anyio
async def test_async_clients(live: Live) -> None:
    body = pose_request(WEDGE, POSES[2], objects=[SQUARE, WEDGE])
    async with AsyncRestClient(live.rest_url) as rest, AsyncGrpcClient(live.grpc_target) as rpc:
        await rest.poses(body)
        assert without_timing(await rpc.poses(body)) == without_timing(await rest.poses(body))
        request, _ = simulate_wrenches(3, 12, seed=11)
        got = [e async for e in rpc.stream_calibration(request["samples"], every=6)]
        assert [e["samples_seen"] for e in got] == [6, 12, 12]
        batch = await rpc.calibrate(request)
        assert batch == await rest.calibrate(request)
        np.testing.assert_allclose(
            [c["rotation_vector"] for c in got[-1]["result"]["corrections"]],
            [c["rotation_vector"] for c in batch["corrections"]],
            atol=1e-6,
        )


def test_retries_and_deadlines() -> None:
    calls: list[int] = []

    def flaky(request: httpx.Request) -> httpx.Response:
        calls.append(1)
        if len(calls) < 3:
            problem = {"type": "urn:graspose:problem:service-unavailable", "status": 503,
                       "title": "Service unavailable", "detail": "busy"}  # fmt: skip
            return httpx.Response(503, json=problem, headers={"Retry-After": "0"})
        return httpx.Response(200, json={"status": "ok"})

    retry = RetryPolicy(attempts=3, backoff_s=0.01)
    with RestClient("http://x", retry=retry, transport=httpx.MockTransport(flaky)) as c:
        assert c.request("GET", "/healthz") == {"status": "ok"}
    assert len(calls) == 3
    calls.clear()
    once = RestClient("http://x", retry=NO_RETRY, transport=httpx.MockTransport(flaky))
    with once, pytest.raises(GrasposeClientError) as err:
        once.request("GET", "/healthz")
    assert err.value.status == 503 and err.value.retryable and len(calls) == 1
    # nothing listens: retried, then UNAVAILABLE, within the deadline
    port = free_port()
    t0 = time.monotonic()
    dead = RestClient(f"http://127.0.0.1:{port}", retry=retry, deadline_s=5.0)
    with dead, pytest.raises(GrasposeClientError) as err:
        dead.poses(pose_request())
    assert err.value.code == "UNAVAILABLE" and time.monotonic() - t0 < 5.0
    dead_rpc = GrpcClient(f"127.0.0.1:{port}", retry=retry, deadline_s=5.0)
    with dead_rpc, pytest.raises(GrasposeClientError) as err:
        dead_rpc.poses(pose_request())
    assert err.value.code == "UNAVAILABLE"


def test_cell_controller_example(live: Live) -> None:
    run = subprocess.run(
        [sys.executable, str(CLIENT / "examples" / "cell_controller.py"),
         "--rest", live.rest_url, "--grpc", live.grpc_target, "--samples", "20"],
        capture_output=True, text=True, timeout=60,
        env={**os.environ, "PYTHONPATH": str(CLIENT)},
    )  # fmt: skip
    assert run.returncode == 0, run.stderr + run.stdout
    # two fingertips on a square leave a family of poses: the cell must not act on it
    square = run.stdout.split("grasp of square")[1].split("grasp of wedge")[0]
    assert "does NOT fix the pose" in square and "not acting on this grasp" in square
    # the wedge is fixed, and the feeder's prior makes its truth the likely one
    wedge = run.stdout.split("grasp of wedge")[1]
    assert "acting on wedge at x=0.0040 y=0.0550 theta=-0.2000" in wedge, run.stdout
    assert "calibration final after 20 samples: weight 98.10 N" in run.stdout


def test_sigterm_stops_the_server_cleanly(live: Live) -> None:
    """Last: SIGTERM shuts down gracefully: gRPC drained and stopped, then the app."""
    live.proc.send_signal(signal.SIGTERM)
    _out, err = live.proc.communicate(timeout=20)
    # uvicorn re-raises the signal once it has shut down: -SIGTERM, or 0 on older versions
    assert live.proc.returncode in (0, -signal.SIGTERM), err
    assert "gRPC stopped" in err
    assert err.index("gRPC stopped") < err.index("Application shutdown complete")
