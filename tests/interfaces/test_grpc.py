"""The gRPC server against a real grpc.aio server on port 0, beside the REST app.

One app (REST + gRPC on one event loop, one PoseService) serves both interfaces, so every
answer is compared with REST's answer to the same body.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc
import httpx
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

from graspose.app.service import PoseService
from graspose.app.settings import Settings
from graspose.core.calibration.wrench_sim import simulate_wrenches
from graspose.grpc import attach_to_app, convert, create_server
from graspose.grpc.gen import calibration_pb2 as cpb
from graspose.rest import create_app
from graspose.wire_json import calibrate_dict
from support.service_fixtures import HAND, POSES, SQUARE, WEDGE, pose_request, without_timing

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

from graspose_client import AsyncGrpcClient, GrasposeClientError, RetryPolicy  # noqa: E402
from graspose_client import convert as client_convert  # noqa: E402

pytestmark = pytest.mark.anyio
ERRORS = np.array([[0.1, -0.05, 0.0], [0.02, 0.08, -0.03], [-0.06, 0.01, 0.04]])
STREAM = "/graspose.v1.CalibrationService/StreamCalibration"


@dataclass
class Stack:
    rest: httpx.AsyncClient
    grpc: AsyncGrpcClient
    channel: Any
    service: PoseService
    port: int


@pytest.fixture(scope="module")
async def stack() -> AsyncIterator[Stack]:
    settings = Settings(grpc_port=0, calibration_max_streams=3, grpc_grace_s=2.0)
    app = create_app(settings)
    attach_to_app(app, settings)
    async with app.router.lifespan_context(app):
        port = app.state.grpc_port
        channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}")
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as rest:
            client = AsyncGrpcClient(transport=channel, deadline_s=20.0)
            yield Stack(rest, client, channel, app.state.service, port)
        await channel.close()


def stream_messages(
    samples: list[dict[str, Any]], settings: dict[str, Any] | None = None, **config: int
) -> list[cpb.CalibrationStreamRequest]:
    head = cpb.StreamConfig(settings=client_convert.settings_message(settings or {}), **config)
    return [cpb.CalibrationStreamRequest(config=head)] + [
        cpb.CalibrationStreamRequest(sample=client_convert.sample_message(s)) for s in samples
    ]


def assert_same_calibration(got: dict[str, Any], want: dict[str, Any], atol: float) -> None:
    assert got["n_samples"] == want["n_samples"]
    assert got["converged"] and want["converged"]
    for key in ("quaternion", "rotation_vector", "euler_zyx"):
        np.testing.assert_allclose(
            [c[key] for c in got["corrections"]], [c[key] for c in want["corrections"]], atol=atol
        )
    assert got["weight"] == pytest.approx(want["weight"], abs=atol * 100)
    assert got["residual_rms"] == pytest.approx(want["residual_rms"], abs=atol * 100)


async def test_health_and_reflection(stack: Stack) -> None:
    health = health_pb2_grpc.HealthStub(stack.channel)
    for name in ("", "graspose.v1.PoseService", "graspose.v1.CalibrationService"):
        answer = await health.Check(health_pb2.HealthCheckRequest(service=name))
        assert answer.status == health_pb2.HealthCheckResponse.SERVING
    refl = reflection_pb2_grpc.ServerReflectionStub(stack.channel)
    call = refl.ServerReflectionInfo(
        iter([reflection_pb2.ServerReflectionRequest(list_services="")])
    )
    names = set()
    async for reply in call:
        names |= {s.name for s in reply.list_services_response.service}
    assert {"graspose.v1.PoseService", "graspose.v1.CalibrationService"} <= names
    assert "grpc.health.v1.Health" in names


async def test_unary_poses_equal_rest(stack: Stack) -> None:
    for obj, pose in ((SQUARE, POSES[1]), (WEDGE, POSES[2])):
        body = pose_request(obj, pose, objects=[SQUARE, WEDGE])
        first = (await stack.rest.post("/v1/poses", json=body)).json()  # solved, now stored
        via_grpc = await stack.grpc.poses(body)
        via_rest = (await stack.rest.post("/v1/poses", json=body)).json()
        assert via_grpc["source"] == via_rest["source"] == "memory"
        assert without_timing(via_grpc) == without_timing(via_rest)
        assert via_grpc["candidates"] == first["candidates"]
        assert via_grpc["candidates"], "the true pose is among the candidates"


async def test_unary_poses_equal_rest_with_false_flags(stack: Stack) -> None:
    body = json.loads((ROOT / "examples/requests/thumb_finger__nonagon.json").read_text())
    assert any(flag is False for row in body["torque_flags"] for flag in row)
    body["options"] = {**body.get("options", {}), "deadline_ms": 5000.0, "mode": "memory"}
    first = (await stack.rest.post("/v1/poses", json=body)).json()
    via_grpc = await stack.grpc.poses(body)
    assert via_grpc["source"] == "memory", "same reading, so the same memory key"
    assert via_grpc["candidates"] == first["candidates"] and first["candidates"]


def test_pose_request_conversion_round_trip() -> None:
    body = pose_request(WEDGE, POSES[0], objects=[SQUARE, WEDGE])
    body |= {
        "torque_flags": [[True, False], [None, True]],
        "link_contacts": [[True, None], [False, False]],
        "palm_contact": False,
        "options": {"joint_noise": 0.001, "mode": "memory", "max_candidates": 7,
                    "deadline_ms": 250.0, "max_nodes": 12345, "faces": "inner"},
    }  # fmt: skip
    back = convert.pose_request_from_message(client_convert.pose_request_message(body))
    assert back == body
    by_id = {"hand_id": "h", "object_ids": ["a", "b"], "joint_angles": [[0.1]],
             "torque_flags": [[None]], "palm_contact": None}  # fmt: skip
    assert convert.pose_request_from_message(client_convert.pose_request_message(by_id)) == by_id


def test_calibration_conversion_round_trip() -> None:
    request, _ = simulate_wrenches(3, 4, tip_masses=[0.01, 0.02, 0.03], raw=True, seed=8)
    request |= {"weight": 50.0, "method": "iterated", "loss": "linear", "max_iterations": 9}
    message = client_convert.calibration_request_message(request)
    back = convert.calibration_request_from_message(message)
    assert back == request
    result = calibrate_dict(simulate_wrenches(3, 6, seed=8)[0])  # weight given, no noise
    assert result["standard_errors"]["weight"] is None
    result["observability"]["information_ratio"] = None  # what an infinite ratio is written as
    msg = convert.calibration_result_message(result)
    assert client_convert.calibration_result_dict(msg) == result


async def test_unary_poses_by_registered_ids(stack: Stack) -> None:
    assert (await stack.rest.put("/v1/hands/g-hand", json=HAND)).status_code == 200
    vertices = {"vertices": SQUARE["vertices"]}
    assert (await stack.rest.put("/v1/objects/g-square", json=vertices)).status_code == 200
    full = pose_request(SQUARE, POSES[3])
    body = {k: full[k] for k in ("joint_angles", "torque_flags")}
    body |= {"hand_id": "g-hand", "object_ids": ["g-square"], "options": {"max_candidates": 5}}
    via_grpc = await stack.grpc.poses(body)
    via_rest = (await stack.rest.post("/v1/poses", json=body)).json()
    assert via_grpc["candidates"] == via_rest["candidates"]
    assert via_grpc["candidates"][0]["object_id"] == "g-square"


async def test_pose_errors_have_codes_and_fields(stack: Stack) -> None:
    body = pose_request(SQUARE, POSES[0])
    body["joint_angles"] = [body["joint_angles"][0][:1], body["joint_angles"][1]]
    with pytest.raises(GrasposeClientError) as err:
        await stack.grpc.poses(body)
    assert err.value.code == "INVALID_ARGUMENT"
    rest = (await stack.rest.post("/v1/poses", json=body)).json()
    assert err.value.field == rest["field"] == "joint_angles[0]"
    with pytest.raises(GrasposeClientError) as err:
        await stack.grpc.poses({**body, "hand": None, "hand_id": "nobody"})
    assert (err.value.code, err.value.field) == ("NOT_FOUND", "hand_id")
    with pytest.raises(GrasposeClientError) as err:
        await stack.grpc.poses({**pose_request(), "options": {"mode": "precomputed"}})
    assert (err.value.code, err.value.field) == ("INVALID_ARGUMENT", "options.mode")


async def test_deadline_exceeded_and_unavailable(stack: Stack) -> None:
    body = pose_request(SQUARE, (0.001, 0.052, 0.31))
    solve = stack.channel.unary_unary(
        "/graspose.v1.PoseService/SolvePoses",
        request_serializer=lambda m: m.SerializeToString(),
        response_deserializer=lambda b: b,
    )
    with pytest.raises(grpc.aio.AioRpcError) as err:
        # a deadline no answer can meet (1 ms was met once: a fast host, a late timer)
        await solve(client_convert.pose_request_message(body), timeout=1e-6)
    assert err.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
    # nothing listens on a port the server just gave back: UNAVAILABLE, after the retries
    probe = await asyncio.get_running_loop().create_server(asyncio.Protocol, "127.0.0.1", 0)
    dead_port = probe.sockets[0].getsockname()[1]
    probe.close()
    await probe.wait_closed()
    retry = RetryPolicy(attempts=2, backoff_s=0.01)
    async with AsyncGrpcClient(f"127.0.0.1:{dead_port}", retry=retry, deadline_s=3.0) as dead:
        with pytest.raises(GrasposeClientError) as cerr:
            await dead.poses(body)
    assert cerr.value.code == "UNAVAILABLE"


async def test_calibrate_and_orient_unary_equal_rest(stack: Stack) -> None:
    request, _ = simulate_wrenches(3, 20, tip_errors=ERRORS, noise=0.02, weight_known=False)
    via_grpc = await stack.grpc.calibrate(request)
    assert via_grpc == (await stack.rest.post("/v1/calibrations", json=request)).json()
    normals = {
        "measured_normals": [[0.99, 0.1, 0.0], [0.0, 1.0, 0.05], [0.0, 0.0, 1.0]],
        "model_normals": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    }
    assert (
        await stack.grpc.orient(normals)
        == (await stack.rest.post("/v1/orientations", json=normals)).json()
    )
    with pytest.raises(GrasposeClientError) as err:
        await stack.grpc.calibrate({**request, "method": "newton"})
    assert (err.value.code, err.value.field) == ("INVALID_ARGUMENT", "method")


async def test_stream_periodic_and_final_equal_batch(stack: Stack) -> None:
    request, truth = simulate_wrenches(3, 25, tip_errors=ERRORS, noise=0.02, weight_known=False)
    samples = request["samples"]
    got = [e async for e in stack.grpc.stream_calibration(samples, {"method": "lm"}, every=10)]
    assert [(e["samples_seen"], e["final"]) for e in got] == [(10, False), (20, False), (25, True)]
    for est in got:
        k = est["samples_seen"]
        assert est["samples_in_window"] == k
        batch = calibrate_dict({"samples": samples[:k], "method": "lm"})
        assert_same_calibration(est["result"], batch, atol=1e-6)
    final = np.array([c["rotation_vector"] for c in got[-1]["result"]["corrections"]])
    np.testing.assert_allclose(final, truth.gauged_corrections, atol=0.1)

    # a stream that ends on a multiple of `every` repeats the last estimate as the final one
    got = [e async for e in stack.grpc.stream_calibration(samples[:20], every=10)]
    assert [(e["samples_seen"], e["final"]) for e in got] == [(10, False), (20, False), (20, True)]
    assert got[-1]["result"] == got[-2]["result"]


async def test_stream_memory_is_bounded_by_the_window(stack: Stack) -> None:
    request, _ = simulate_wrenches(3, 30, tip_errors=ERRORS, seed=7)
    samples = request["samples"]
    got = [e async for e in stack.grpc.stream_calibration(samples, every=12, window=9)]
    assert [(e["samples_seen"], e["samples_in_window"]) for e in got] == [
        (12, 9), (24, 9), (30, 9),
    ]  # fmt: skip
    assert_same_calibration(got[-1]["result"], calibrate_dict({"samples": samples[-9:]}), 1e-6)
    # the server's bound wins over a larger window asked for
    async with stack.service.calibration_stream({}, window=10**9) as stream:
        assert stream.window == stack.service.settings.calibration_window


async def test_stream_bad_messages(stack: Stack) -> None:
    request, _ = simulate_wrenches(3, 6, seed=2)
    samples = [dict(s) for s in request["samples"]]
    samples[2] = {"forces": [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]}
    with pytest.raises(GrasposeClientError) as err:
        _ = [e async for e in stack.grpc.stream_calibration(samples, every=5)]
    assert (err.value.code, err.value.field) == ("INVALID_ARGUMENT", "samples[2].forces")

    raw = stack.channel.stream_stream(
        STREAM,
        request_serializer=lambda m: m.SerializeToString(),
        response_deserializer=cpb.CalibrationEstimate.FromString,
    )
    good = stream_messages(request["samples"][:3])
    cases = {
        "config": good[1:],  # no config first
        "samples[1]": good[:2] + good[:1],  # a second config
        "method": stream_messages(request["samples"], {"method": "newton"}),
    }
    bad_matrix = good[1].sample.__deepcopy__()
    bad_matrix.hand_rotation.values[:] = [1.0] * 8
    cases["samples[0].hand_rotation"] = [good[0], cpb.CalibrationStreamRequest(sample=bad_matrix)]
    for field, messages in cases.items():
        call = raw(iter(messages))
        with pytest.raises(grpc.aio.AioRpcError) as rerr:
            _ = [e async for e in call]
        assert rerr.value.code() == grpc.StatusCode.INVALID_ARGUMENT, field
        meta = dict(rerr.value.trailing_metadata() or ())
        assert meta.get("graspose-field") == field, rerr.value.details()
    with pytest.raises(grpc.aio.AioRpcError) as rerr:
        _ = [e async for e in raw(iter(good[:1]))]  # config, then nothing: no sample at all
    assert rerr.value.code() == grpc.StatusCode.INVALID_ARGUMENT


async def _wait_for(predicate: Any, timeout: float = 5.0) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not predicate():
        assert loop.time() < end, "timed out"
        await asyncio.sleep(0.01)


async def test_stream_cancellation_and_stream_limit(stack: Stack) -> None:
    request, _ = simulate_wrenches(3, 5, seed=4)
    release = asyncio.Event()

    async def slow() -> AsyncIterator[dict[str, Any]]:
        for s in request["samples"]:
            yield s
        await release.wait()

    async def consume() -> list[dict[str, Any]]:
        return [e async for e in stack.grpc.stream_calibration(slow(), every=5)]

    tasks = [asyncio.create_task(consume()) for _ in range(3)]
    await _wait_for(lambda: stack.service.active_streams == 3)
    # the limit is 3 open streams.  (Another connection: a refused stream on a channel that
    # carries open streams whose writers are blocked reaches a grpc.aio client as INTERNAL.)
    try:
        async with AsyncGrpcClient(f"127.0.0.1:{stack.port}") as other:
            with pytest.raises(GrasposeClientError) as err:
                _ = [e async for e in other.stream_calibration(request["samples"])]
        assert err.value.code == "UNAVAILABLE"
    finally:
        for task in tasks:
            task.cancel()
    await _wait_for(lambda: stack.service.active_streams == 0)
    got = [e async for e in stack.grpc.stream_calibration(request["samples"], every=5)]
    assert got[-1]["final"] and got[-1]["samples_seen"] == 5
    release.set()


async def test_shutdown_drains_open_streams(stack: Stack) -> None:
    server, port = create_server("127.0.0.1:0", stack.service)
    await server.start()
    request, _ = simulate_wrenches(3, 8, seed=6)
    gate = asyncio.Event()

    async def samples() -> AsyncIterator[dict[str, Any]]:
        for i, s in enumerate(request["samples"]):
            if i == 4:
                await gate.wait()
            yield s

    async with AsyncGrpcClient(f"127.0.0.1:{port}") as client:
        got: list[dict[str, Any]] = []

        async def consume() -> None:
            async for e in client.stream_calibration(samples(), every=4):
                got.append(e)

        task = asyncio.create_task(consume())
        await _wait_for(lambda: len(got) == 1)
        stopping = asyncio.create_task(server.stop(5.0))
        await asyncio.sleep(0.2)
        assert not stopping.done()  # the open stream holds the server
        gate.set()
        await asyncio.wait_for(task, 5.0)
        await asyncio.wait_for(stopping, 5.0)
    assert [(e["samples_seen"], e["final"]) for e in got] == [(4, False), (8, False), (8, True)]


def test_generated_stubs_are_current() -> None:
    run = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "gen_proto.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
