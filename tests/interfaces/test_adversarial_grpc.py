"""Adversarial gRPC inputs: INVALID_ARGUMENT naming the field, a bounded answer, or a clear code.

A real ``grpc.aio`` server (``create_server("127.0.0.1:0", service)``) over the service of a
REST app (a real solver pool, the embedded store), driven with raw stubs so nothing on the
client side validates first.  Messages are built from the same dictionaries as the REST
gallery (``clients/python``'s converter); NaN and infinity travel as doubles, unknown enum
numbers as ints.  Then: oversized messages, a 10^4-sample calibration stream (10^5 in
``python tests/interfaces/test_adversarial_grpc.py --samples 100000``), cancellation,
garbage samples, a silent client, and more streams than ``calibration_max_streams``.
"""

from __future__ import annotations

import argparse
import asyncio
import copy
import math
import sys
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from graspose.app.service import PoseService
from graspose.app.settings import Settings
from graspose.core.calibration.wrench_sim import simulate_wrenches
from graspose.grpc import create_server
from graspose.grpc.gen import calibration_pb2 as cpb
from graspose.grpc.gen import poses_pb2 as ppb
from graspose.rest import create_app
from support.bad_requests import base, big_hand, explosion, polygon, with_, without
from support.service_fixtures import HAND, SQUARE

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

from graspose_client import convert as cc  # noqa: E402

pytestmark = [pytest.mark.anyio, pytest.mark.serial]  # wall-clock bounds: run alone
MAX_MESSAGE = 1 << 20
MAX_STREAMS = 3
SOLVE = "/graspose.v1.PoseService/SolvePoses"
CALIBRATE = "/graspose.v1.CalibrationService/Calibrate"
ORIENT = "/graspose.v1.CalibrationService/FitOrientation"
STREAM = "/graspose.v1.CalibrationService/StreamCalibration"
INVALID = grpc.StatusCode.INVALID_ARGUMENT
Body = dict[str, Any]


@dataclass
class Rig:
    service: PoseService
    port: int
    channel: Any

    def unary(self, method: str, response: Any) -> Any:
        return self.channel.unary_unary(
            method, request_serializer=_serialize, response_deserializer=response.FromString
        )

    def stream(self, channel: Any = None) -> Any:
        return (channel or self.channel).stream_stream(
            STREAM,
            request_serializer=_serialize,
            response_deserializer=cpb.CalibrationEstimate.FromString,
        )


def _serialize(msg: Any) -> bytes:
    if isinstance(msg, bytes):
        return msg
    out: bytes = msg.SerializeToString()
    return out


@pytest.fixture(scope="module")
async def rig() -> AsyncIterator[Rig]:
    settings = Settings(
        workers=1,
        grpc_max_message_bytes=MAX_MESSAGE,
        calibration_max_streams=MAX_STREAMS,
        deadline_margin_ms=4000.0,
    )
    app = create_app(settings)
    async with app.router.lifespan_context(app):
        service: PoseService = app.state.service
        server, port = create_server("127.0.0.1:0", service, settings)
        await server.start()
        options = [("grpc.max_send_message_length", 8 * MAX_MESSAGE)]
        channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}", options=options)
        try:
            yield Rig(service, port, channel)
        finally:
            await channel.close()
            await server.stop(1.0)


def field_of(err: grpc.aio.AioRpcError) -> str | None:
    meta = dict(err.trailing_metadata() or ())
    value = meta.get("graspose-field")
    return None if value is None else str(value)


async def expect_error(
    call: Any, request: Any, code: Any, field: str | None, timeout: float = 30.0
) -> grpc.aio.AioRpcError:
    with pytest.raises(grpc.aio.AioRpcError) as err:
        await call(request, timeout=timeout)
    assert err.value.code() == code, (err.value.code(), err.value.details())
    if field is not None:
        assert field_of(err.value) == field, err.value.details()
        if code == INVALID:
            assert (err.value.details() or "").startswith(field), err.value.details()
    return err.value


# ------------------------------------------------------------------------ gallery


def nan_at(path: str, value: float = math.nan) -> Callable[[], Body]:
    return lambda: with_(path, value)


@dataclass(frozen=True)
class Bad:
    name: str
    field: str
    body: Callable[[], Body]
    code: Any = INVALID
    patch: Callable[[Any], None] | None = None


def _flag_patch(value: int) -> Callable[[Any], None]:
    def patch(msg: Any) -> None:
        msg.torque_flags[1].flags[0] = value

    return patch


def _no_palm(msg: Any) -> None:
    msg.hand.ClearField("palm")


POSES = [
    Bad("nan-angle", "joint_angles[0][0]", nan_at("joint_angles[0][0]")),
    Bad("inf-angle", "joint_angles[1][1]", nan_at("joint_angles[1][1]", math.inf)),
    Bad("minus-inf-angle", "joint_angles[0][1]", nan_at("joint_angles[0][1]", -math.inf)),
    Bad("nan-palm-width", "hand.palm.width", nan_at("hand.palm.width")),
    Bad("inf-link-length", "hand.fingers[0].links[0].length",
        nan_at("hand.fingers[0].links[0].length", math.inf)),
    Bad("nan-vertex", "objects[0].vertices[2][1]", nan_at("objects[0].vertices[2][1]")),
    Bad("nan-base", "hand.fingers[1].base[0]", nan_at("hand.fingers[1].base[0]")),
    Bad("nan-limit", "hand.fingers[0].joint_limits[0][1]",
        nan_at("hand.fingers[0].joint_limits[0][1]")),
    Bad("nan-deadline", "options.deadline_ms", nan_at("options.deadline_ms")),
    Bad("inf-deadline", "options.deadline_ms", nan_at("options.deadline_ms", math.inf)),
    Bad("nan-noise", "options.joint_noise", nan_at("options.joint_noise")),
    Bad("angles-one-finger-short", "joint_angles",
        lambda: with_("joint_angles", base()["joint_angles"][:1])),
    Bad("angles-joint-short", "joint_angles[1]", lambda: with_("joint_angles[1]", [0.1])),
    Bad("flags-finger-short", "torque_flags", lambda: with_("torque_flags", [[True, True]])),
    Bad("flags-joint-long", "torque_flags[0]", lambda: with_("torque_flags[0]", [True] * 3)),
    Bad("flag-out-of-enum", "torque_flags[1][0]", base, patch=_flag_patch(7)),
    Bad("flag-negative", "torque_flags[1][0]", base, patch=_flag_patch(-1)),
    Bad("link-contacts-short", "link_contacts[1]",
        lambda: with_("link_contacts", [[True, None], [False]])),
    Bad("limits-fewer-than-links", "hand.fingers[0].joint_limits",
        lambda: with_("hand.fingers[0].joint_limits", [[-0.5, 1.6]])),
    Bad("polygon-over-the-vertex-limit", "objects[0].vertices",
        lambda: with_("objects[0].vertices", polygon(65))),
    Bad("polygon-10k-vertices", "objects[0].vertices",
        lambda: with_("objects[0].vertices", polygon(10_000))),
    Bad("polygon-self-intersecting", "objects[0].vertices",
        lambda: with_("objects[0].vertices", [[0, 0], [0.02, 0.02], [0.02, 0], [0, 0.02]])),
    Bad("polygon-zero-area", "objects[0].vertices",
        lambda: with_("objects[0].vertices", [[0, 0], [0.01, 0], [0.02, 0]])),
    Bad("polygon-duplicate-vertex", "objects[0].vertices[1]",
        lambda: with_("objects[0].vertices", [[0, 0], [0.02, 0], [0.02, 0], [0.02, 0.02]])),
    Bad("polygon-clockwise", "objects[0].vertices",
        lambda: with_("objects[0].vertices", polygon(5, ccw=False))),
    Bad("polygon-two-vertices", "objects[0].vertices",
        lambda: with_("objects[0].vertices", [[0, 0], [0.02, 0]])),
    Bad("too-many-objects", "objects",
        lambda: with_("objects", [{"id": f"o{i}", "vertices": polygon(4)} for i in range(17)])),
    Bad("duplicate-object-ids", "objects", lambda: with_("objects", [SQUARE, SQUARE])),
    Bad("no-object", "objects", lambda: with_("objects", [])),
    Bad("zero-length-link", "hand.fingers[0].links[0].length",
        lambda: with_("hand.fingers[0].links[0].length", 0.0)),
    Bad("sub-micrometre-link", "hand.fingers[0].links[0].length",
        lambda: with_("hand.fingers[0].links[0].length", 1e-300)),
    Bad("zero-width-link", "hand.fingers[0].links[1].width",
        lambda: with_("hand.fingers[0].links[1].width", 0.0)),
    Bad("zero-width-palm", "hand.palm.width", lambda: with_("hand.palm.width", 0.0)),
    Bad("zero-length-palm", "hand.palm.end", lambda: with_("hand.palm.end", HAND["palm"]["start"])),
    Bad("no-palm", "hand.palm", base, patch=_no_palm),
    Bad("inverted-joint-limits", "hand.fingers[1].joint_limits[0]",
        lambda: with_("hand.fingers[1].joint_limits[0]", [1.6, -0.5])),
    Bad("joint-range-over-a-turn", "hand.fingers[0].joint_limits[1]",
        lambda: with_("hand.fingers[0].joint_limits[1]", [-4.0, 4.0])),
    Bad("flex-zero", "hand.fingers[0].flex", lambda: with_("hand.fingers[0].flex", 0)),
    Bad("flex-two", "hand.fingers[1].flex", lambda: with_("hand.fingers[1].flex", 2)),
    Bad("no-fingers", "hand.fingers", lambda: with_("hand.fingers", [])),
    Bad("nine-fingers", "hand.fingers", lambda: with_("hand", big_hand(9, 1))),
    Bad("nine-links", "hand.fingers[0].links", lambda: with_("hand", big_hand(1, 9))),
    Bad("angle-outside-limits", "joint_angles[0][1]", lambda: with_("joint_angles[0][1]", 3.0)),
    Bad("long-finger-name", "hand.fingers[0].name",
        lambda: with_("hand.fingers[0].name", "x" * 100_000)),
    Bad("long-object-id", "objects[0].id", lambda: with_("objects[0].id", "x" * 129)),
    Bad("object-id-with-control-chars", "objects[0].id",
        lambda: with_("objects[0].id", "sq\u0000are\n")),
    Bad("mode-unknown", "options.mode", lambda: with_("options.mode", "fast")),
    Bad("mode-long", "options.mode", lambda: with_("options.mode", "m" * 100_000)),
    Bad("faces-unknown", "options.faces", lambda: with_("options.faces", "outer")),
    Bad("max-candidates-zero", "options.max_candidates",
        lambda: with_("options.max_candidates", 0)),
    Bad("max-nodes-negative", "options.max_nodes", lambda: with_("options.max_nodes", -5)),
    Bad("deadline-zero", "options.deadline_ms", lambda: with_("options.deadline_ms", 0.0)),
    Bad("noise-negative", "options.joint_noise", lambda: with_("options.joint_noise", -1e-3)),
    Bad("no-hand", "hand", lambda: without("hand")),
    Bad("unknown-hand-id", "hand_id", lambda: {**without("hand"), "hand_id": "nobody"},
        code=grpc.StatusCode.NOT_FOUND),
    Bad("unknown-object-id", "object_ids[0]",
        lambda: {**without("objects"), "object_ids": ["nothing"]},
        code=grpc.StatusCode.NOT_FOUND),
]  # fmt: skip


#: Ids REST's schema refuses (422) that gRPC looks up first: NOT_FOUND, and for a 100 kB id
#: the NOT_FOUND details (the whole id) exceed the client's 16 KiB metadata limit, so the
#: client sees RESOURCE_EXHAUSTED "Stream removed".
MALFORMED_IDS = [
    Bad("long-hand-id", "hand_id", lambda: {**without("hand"), "hand_id": "h" * 100_000}),
    Bad("hand-id-with-spaces", "hand_id", lambda: {**without("hand"), "hand_id": "my hand"}),
    Bad("long-object-ids", "object_ids[0]",
        lambda: {**without("objects"), "object_ids": ["o" * 200]}),
]  # fmt: skip


def pose_message(case: Bad) -> Any:
    msg = cc.pose_request_message(case.body())
    if case.patch is not None:
        case.patch(msg)
    return msg


@pytest.mark.parametrize("case", POSES, ids=[c.name for c in POSES])
async def test_pose_gallery(rig: Rig, case: Bad) -> None:
    t0 = time.perf_counter()
    await expect_error(
        rig.unary(SOLVE, ppb.PoseResponse), pose_message(case), case.code, case.field
    )
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("case", MALFORMED_IDS, ids=[c.name for c in MALFORMED_IDS])
async def test_malformed_ids_are_invalid_argument(rig: Rig, case: Bad) -> None:
    await expect_error(rig.unary(SOLVE, ppb.PoseResponse), pose_message(case), INVALID, case.field)


def calibration(n: int = 8, seed: int = 3) -> Body:
    return copy.deepcopy(simulate_wrenches(3, n, seed=seed)[0])


CALIBRATIONS = [
    ("nan-force", "samples[0].forces", lambda: with_("samples[0].forces[0][0]", math.nan,
                                                        calibration())),
    ("inf-force", "samples[3].forces", lambda: with_("samples[3].forces[2][1]", math.inf,
                                                        calibration())),
    ("tip-count-changes", "samples[2].forces",
     lambda: with_("samples[2].forces", [[0.0, 0.0, 1.0]], calibration())),
    ("all-zero", "samples", lambda: {"samples": [{"forces": [[0.0, 0.0, 0.0]] * 3}] * 5}),
    ("no-samples", "samples", lambda: {"samples": []}),
    ("over-the-sample-limit", "samples",
     lambda: {"samples": [{"forces": [[0.0, 0.0, 1.0]]}] * 20_001}),
    ("unknown-method", "method", lambda: {**calibration(), "method": "newton"}),
    ("unknown-frame", "frame", lambda: {**calibration(), "frame": "tool"}),
    ("unknown-loss", "loss", lambda: {**calibration(), "loss": "cauchy"}),
    ("nan-weight", "weight", lambda: {**calibration(), "weight": math.nan}),
    ("negative-weight", "weight", lambda: {**calibration(), "weight": -1.0}),
    ("max-iterations-huge", "max_iterations", lambda: {**calibration(), "max_iterations": 10**9}),
    ("tip-masses-mismatch", "tip_masses", lambda: {**calibration(), "tip_masses": [0.1]}),
    ("not-a-rotation", "samples[0].tip_rotations[0]",
     lambda: {"samples": [{"raw_forces": [[0.0, 0.0, 1.0]],
                           "tip_rotations": [[[2, 0, 0], [0, 1, 0], [0, 0, 1]]]}] * 5}),
]  # fmt: skip


def _short_matrix(msg: Any) -> None:
    del msg.samples[1].tip_rotations[0].values[3:]


@pytest.mark.parametrize(
    ("field", "body"), [(f, b) for _, f, b in CALIBRATIONS], ids=[n for n, _, _ in CALIBRATIONS]
)
async def test_calibration_gallery(rig: Rig, field: str, body: Callable[[], Body]) -> None:
    call = rig.unary(CALIBRATE, cpb.CalibrationResult)
    await expect_error(call, cc.calibration_request_message(body()), INVALID, field)


async def test_calibration_matrix_of_three_values(rig: Rig) -> None:
    request, _ = simulate_wrenches(3, 5, raw=True, seed=5)
    msg = cc.calibration_request_message(request)
    _short_matrix(msg)
    call = rig.unary(CALIBRATE, cpb.CalibrationResult)
    await expect_error(call, msg, INVALID, "samples[1].tip_rotations")


async def test_orientation_gallery(rig: Rig) -> None:
    call = rig.unary(ORIENT, cpb.OrientationResult)
    eye = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    cases: dict[str, Body] = {
        "m": {"measured_normals": eye[:2], "model_normals": eye[:2]},
        "measured_normals[1]": {"measured_normals": [eye[0], [0, 0, 0], eye[2]],
                                "model_normals": eye},
        "model_normals[2]": {"measured_normals": eye,
                             "model_normals": [eye[0], eye[1], [math.nan, 0, 1]]},
    }  # fmt: skip
    for field, body in cases.items():
        err = await expect_error(call, cc.orientation_request_message(body), INVALID, None)
        assert field_of(err) is not None and field_of(err).startswith(field.split("[")[0])  # type: ignore[union-attr]


async def test_explosion_is_cut(rig: Rig) -> None:
    """Many objects x vertices x faces with a small deadline: ``complete: false``, in time."""
    body = explosion(16, 8, 4, 3, {"deadline_ms": 50.0, "faces": "inner"})
    t0 = time.perf_counter()
    answer = await rig.unary(SOLVE, ppb.PoseResponse)(cc.pose_request_message(body), timeout=30)
    assert answer.complete is False and time.perf_counter() - t0 < 5.0


async def test_grpc_deadline_cuts_a_long_search(rig: Rig) -> None:
    """A gRPC deadline shorter than options.deadline_ms cuts the budget (a search of >3 s)."""
    body = explosion(8, 8, 4, 3, {"deadline_ms": 60_000.0, "faces": "inner", "joint_noise": 0.1})
    t0 = time.perf_counter()
    answer = await rig.unary(SOLVE, ppb.PoseResponse)(cc.pose_request_message(body), timeout=2.0)
    assert answer.complete is False and time.perf_counter() - t0 < 2.0


async def test_garbage_bytes_are_not_an_internal_error(rig: Rig) -> None:
    """A body that is not a PoseRequest at all."""
    call = rig.channel.unary_unary(
        SOLVE, request_serializer=_serialize, response_deserializer=ppb.PoseResponse.FromString
    )
    with pytest.raises(grpc.aio.AioRpcError) as err:
        await call(b"\xff" * 64, timeout=10)
    assert err.value.code() != grpc.StatusCode.OK
    await assert_healthy(rig)


async def test_undecodable_request_is_invalid_argument(rig: Rig) -> None:
    msg = cc.pose_request_message(base())
    msg.objects[0].id = "square"
    raw = msg.SerializeToString().replace(b"square", b"squ\xffre")
    call = rig.channel.unary_unary(
        SOLVE, request_serializer=_serialize, response_deserializer=ppb.PoseResponse.FromString
    )
    with pytest.raises(grpc.aio.AioRpcError) as err:
        await call(raw, timeout=10)
    assert err.value.code() == INVALID, (err.value.code(), err.value.details())


# ------------------------------------------------------------------ message sizes


async def assert_healthy(rig: Rig) -> None:
    health = health_pb2_grpc.HealthStub(rig.channel)
    answer = await health.Check(health_pb2.HealthCheckRequest(service=""), timeout=15)
    assert answer.status == health_pb2.HealthCheckResponse.SERVING
    reply = await rig.unary(SOLVE, ppb.PoseResponse)(cc.pose_request_message(base()), timeout=60)
    assert reply.candidates


async def test_oversized_messages(rig: Rig) -> None:
    """Over ``grpc_max_message_bytes``: RESOURCE_EXHAUSTED, and the server stays healthy."""
    big = {"samples": [{"forces": [[0.1, 0.2, 9.8]] * 16}] * 20_000}
    msg = cc.calibration_request_message(big)
    assert msg.ByteSize() > MAX_MESSAGE
    await expect_error(
        rig.unary(CALIBRATE, cpb.CalibrationResult), msg, grpc.StatusCode.RESOURCE_EXHAUSTED, None
    )
    pose = cc.pose_request_message(base())
    pose.objects[0].id = "x" * (MAX_MESSAGE + 10)
    await expect_error(
        rig.unary(SOLVE, ppb.PoseResponse), pose, grpc.StatusCode.RESOURCE_EXHAUSTED, None
    )
    # one oversized sample inside a stream ends that stream, not the server
    head = cpb.CalibrationStreamRequest(config=cpb.StreamConfig())
    one = cpb.CalibrationStreamRequest(sample=sample(big["samples"][0]))
    huge = cpb.CalibrationStreamRequest(
        sample=cpb.Sample(forces=[cpb.Vec3(x=1.0, y=2.0, z=3.0)] * (MAX_MESSAGE // 10))
    )
    call = rig.stream()(iter([head, one, huge]), timeout=10)
    with pytest.raises(grpc.aio.AioRpcError) as err:
        _ = [e async for e in call]
    assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    await wait_for(lambda: rig.service.active_streams == 0)
    await assert_healthy(rig)


# ------------------------------------------------------------------------ streams


async def wait_for(predicate: Callable[[], bool], timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, "timed out"
        await asyncio.sleep(0.01)


def sample(data: Body) -> cpb.Sample:
    """A sample dictionary as the server's message type (via the client's converter)."""
    return cpb.Sample.FromString(cc.sample_message(data).SerializeToString())


def sample_messages(n: int, seed: int = 11) -> Iterator[cpb.CalibrationStreamRequest]:
    """``n`` samples, cycling over one simulated batch of 500 (nothing is held but that)."""
    request, _ = simulate_wrenches(3, 500, seed=seed)
    messages = [cpb.CalibrationStreamRequest(sample=sample(s)) for s in request["samples"]]
    for k in range(n):
        yield messages[k % len(messages)]


def _rss_kib(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


async def long_stream(rig: Rig, n: int, every: int, window: int) -> dict[str, Any]:
    """Send ``n`` samples; returns the estimates' counts, the time and the RSS growth."""

    async def messages() -> AsyncIterator[cpb.CalibrationStreamRequest]:
        yield cpb.CalibrationStreamRequest(config=cpb.StreamConfig(every=every, window=window))
        for i, m in enumerate(sample_messages(n)):
            if i % 1000 == 0:
                await asyncio.sleep(0)
            yield m

    rss0, t0 = _rss_kib("VmRSS"), time.perf_counter()
    peak = rss0
    estimates: list[tuple[int, int, bool]] = []
    async for est in rig.stream()(messages(), timeout=600):
        estimates.append((est.samples_seen, est.samples_in_window, est.final))
        peak = max(peak, _rss_kib("VmRSS"))
        last = est
    elapsed = time.perf_counter() - t0
    return {
        "samples": n,
        "estimates": estimates,
        "seconds": elapsed,
        "samples_per_s": n / elapsed,
        "rss_growth_mib": (max(peak, _rss_kib("VmRSS")) - rss0) / 1024,
        "final_converged": last.result.converged,
        "final_n_samples": last.result.n_samples,
    }


async def test_long_stream_is_bounded(rig: Rig) -> None:
    """10^4 samples (10^5: run this file as a script) in a 500-sample window, 5 estimates."""
    n, window = 10_000, 500
    out = await long_stream(rig, n, every=2_500, window=window)
    assert out["estimates"][-1] == (n, window, True), out
    assert [e[0] for e in out["estimates"]] == [2500, 5000, 7500, 10_000, 10_000]
    assert out["final_converged"] and out["final_n_samples"] == window
    assert out["rss_growth_mib"] < 64, out
    assert out["seconds"] < 45, out


async def test_client_cancels_mid_stream(rig: Rig) -> None:
    gate = asyncio.Event()

    async def messages() -> AsyncIterator[cpb.CalibrationStreamRequest]:
        yield cpb.CalibrationStreamRequest(config=cpb.StreamConfig(every=5))
        for m in sample_messages(5):
            yield m
        await gate.wait()

    call = rig.stream()(messages(), timeout=30)
    first = await call.read()
    assert first.samples_seen == 5
    assert rig.service.active_streams == 1
    call.cancel()
    await wait_for(lambda: rig.service.active_streams == 0)
    gate.set()
    await assert_healthy(rig)


@pytest.mark.parametrize(
    ("k", "field", "bad"),
    [
        (7, "samples[7].forces", cpb.Sample(forces=[cpb.Vec3(x=math.nan, y=0, z=1)] * 3)),
        (3, "samples[3].forces", cpb.Sample(forces=[cpb.Vec3(x=0, y=0, z=1)])),
        (0, "samples[0]", cpb.Sample()),
        (4, "samples[4].tip_rotations",
         cpb.Sample(raw_forces=[cpb.Vec3(x=0, y=0, z=1)] * 3,
                    tip_rotations=[cpb.Matrix3(values=[1.0] * 8)] * 3)),
        (12, "samples[12].forces",
         cpb.Sample(forces=[cpb.Vec3(x=1e308, y=1e308, z=-math.inf)] * 3)),
    ],
    ids=["nan", "tip-count", "empty", "short-matrix", "inf"],
)  # fmt: skip
async def test_garbage_samples_end_the_stream(
    rig: Rig, k: int, field: str, bad: cpb.Sample
) -> None:
    good = list(sample_messages(k))
    messages = [cpb.CalibrationStreamRequest(config=cpb.StreamConfig(every=5)), *good]
    messages.append(cpb.CalibrationStreamRequest(sample=bad))
    messages += list(sample_messages(3))
    call = rig.stream()(iter(messages), timeout=30)
    seen = []
    with pytest.raises(grpc.aio.AioRpcError) as err:
        async for est in call:
            seen.append(est.samples_seen)
    assert err.value.code() == INVALID, err.value.details()
    assert (field_of(err.value) or "").startswith(field), err.value.details()
    assert seen == [s for s in (5, 10) if s <= k], "the estimates before the bad sample came"
    await wait_for(lambda: rig.service.active_streams == 0)


async def test_silent_client_is_ended_by_its_deadline(rig: Rig) -> None:
    forever = asyncio.Event()

    async def nothing() -> AsyncIterator[cpb.CalibrationStreamRequest]:
        await forever.wait()
        yield cpb.CalibrationStreamRequest()

    async def config_only() -> AsyncIterator[cpb.CalibrationStreamRequest]:
        yield cpb.CalibrationStreamRequest(config=cpb.StreamConfig())
        await forever.wait()

    for gen in (nothing, config_only):
        t0 = time.perf_counter()
        call = rig.stream()(gen(), timeout=1.0)
        with pytest.raises(grpc.aio.AioRpcError) as err:
            _ = [e async for e in call]
        assert err.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
        assert time.perf_counter() - t0 < 5.0
        await wait_for(lambda: rig.service.active_streams == 0)
    forever.set()


async def test_more_streams_than_allowed(rig: Rig) -> None:
    """``MAX_STREAMS`` holders keep their slots; the rest get UNAVAILABLE; nothing is lost."""
    gate = asyncio.Event()
    channels = [grpc.aio.insecure_channel(f"127.0.0.1:{rig.port}") for _ in range(MAX_STREAMS + 4)]

    def holder_messages() -> AsyncIterator[cpb.CalibrationStreamRequest]:
        async def gen() -> AsyncIterator[cpb.CalibrationStreamRequest]:
            yield cpb.CalibrationStreamRequest(config=cpb.StreamConfig(every=100))
            for m in sample_messages(30):
                yield m
            await gate.wait()
            for m in sample_messages(20, seed=12):
                yield m

        return gen()

    async def holder(channel: Any) -> list[tuple[int, bool]]:
        return [(e.samples_seen, e.final) async for e in rig.stream(channel)(holder_messages())]

    try:
        holders = [asyncio.create_task(holder(ch)) for ch in channels[:MAX_STREAMS]]
        await wait_for(lambda: rig.service.active_streams == MAX_STREAMS)
        refused = 0
        for ch in channels[MAX_STREAMS:]:
            head = cpb.CalibrationStreamRequest(config=cpb.StreamConfig())
            call = rig.stream(ch)(iter([head, *sample_messages(5)]), timeout=10)
            with pytest.raises(grpc.aio.AioRpcError) as err:
                _ = [e async for e in call]
            assert err.value.code() == grpc.StatusCode.UNAVAILABLE, err.value.details()
            refused += 1
        assert refused == 4 and rig.service.active_streams == MAX_STREAMS
        gate.set()
        results = await asyncio.wait_for(asyncio.gather(*holders), 30)
        assert all(r == [(50, True)] for r in results), results
        await wait_for(lambda: rig.service.active_streams == 0)
    finally:
        gate.set()
        for ch in channels:
            await ch.close()


# ------------------------------------------------------------------ the long run


async def _main(samples: int, every: int, window: int) -> dict[str, Any]:
    settings = Settings(workers=1, calibration_window=max(window, 1))
    app = create_app(settings, warm_pool=False)
    async with app.router.lifespan_context(app):
        server, port = create_server("127.0.0.1:0", app.state.service, settings)
        await server.start()
        channel = grpc.aio.insecure_channel(f"127.0.0.1:{port}")
        try:
            out = await long_stream(Rig(app.state.service, port, channel), samples, every, window)
        finally:
            await channel.close()
            await server.stop(1.0)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="A long calibration stream: time and RSS growth.")
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--every", type=int, default=20_000)
    ap.add_argument("--window", type=int, default=2_000)
    a = ap.parse_args()
    result = asyncio.run(_main(a.samples, a.every, a.window))
    est = result.pop("estimates")
    print({**result, "estimates": len(est), "last": est[-1]})
