"""Access control: API keys per robot cell (REST header, gRPC metadata), each cell confined.

With keys on, a call without a valid key is refused (401 / UNAUTHENTICATED), and the key's cell
prefixes every memory namespace and registered id: one cell can neither read nor overwrite
another's entries, hands or objects.  The REST + gRPC stack runs on a real Redis so the key
layout in the store is checked too.
"""

from __future__ import annotations

import sys
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc
import httpx
import pytest
from pydantic import ValidationError

from graspose.app.access import SHARED, AccessPolicy, Cell, key_from_headers, parse_api_keys
from graspose.app.errors import AuthenticationError
from graspose.app.memory import memory_key
from graspose.app.service import PoseService
from graspose.app.settings import Settings
from graspose.grpc import attach_to_app
from graspose.rest import create_app
from graspose.wire_json import parse_pose_request
from memory_store import MemoryEntry, StoredConfiguration
from memory_store.codec import encode_entry
from support.redis_server import RedisServer
from support.service_fixtures import HAND, POSES, SQUARE, WEDGE, pose_request

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

from graspose_client import AsyncGrpcClient, AsyncRestClient, GrasposeClientError  # noqa: E402

pytestmark = pytest.mark.anyio

KEY_A = "cell-a-key-0123456789"
KEY_A2 = "cell-a-rotated-key-42"
KEY_B = "cell-b-key-9876543210"
API_KEYS = f"cellA={KEY_A},cellA={KEY_A2},cellB={KEY_B}"
PROBLEM = "application/problem+json"


# ------------------------------------------------------------------ policy


def test_parse_api_keys_maps_keys_to_cells() -> None:
    assert parse_api_keys(API_KEYS) == {KEY_A: "cellA", KEY_A2: "cellA", KEY_B: "cellB"}


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "one or more"),
        ("cellA", "not cell=key"),
        ("cell A=0123456789abcdefgh", "cell name"),
        ("cellA=short", "at least 16"),
        ("cellA=0123456789abcdefgh,cellB=0123456789abcdefgh", "repeats the key"),
        # Written the wrong way round: the key passes as a cell name, "cellA" is too short.
        ("0123456789abcdefgh0123456789abcd=cellA", "at least 16"),
    ],
)
def test_bad_api_keys_are_refused_without_echoing_keys(text: str, words: str) -> None:
    with pytest.raises(ValueError, match=words) as info:
        parse_api_keys(text)
    for secret in ("0123456789abcdefgh", "short"):
        assert secret not in str(info.value)


def test_policy_authenticates_by_key() -> None:
    policy = AccessPolicy.from_text(API_KEYS)
    assert policy.enabled and policy.cells == {"cellA", "cellB"}
    assert policy.authenticate(KEY_A) == Cell("cellA") == policy.authenticate(KEY_A2)
    assert policy.authenticate(KEY_B) == Cell("cellB")
    for bad in (None, "", "cell-a-key-012345678", KEY_A + "x"):
        with pytest.raises(AuthenticationError):
            policy.authenticate(bad)
    assert AccessPolicy.from_text(None).authenticate(None) is SHARED


def test_cells_qualify_namespaces_and_ids() -> None:
    assert SHARED.namespace("f" * 64) == "f" * 64 and SHARED.resource_id("g") == "g"
    assert Cell("cellA").namespace("f" * 64) == "cellA." + "f" * 64
    assert Cell("cellA").resource_id("g") == "cellA/g"


def test_key_from_headers() -> None:
    assert key_from_headers([("X-API-Key", " k1 ")]) == "k1"
    assert key_from_headers([("authorization", "Bearer k2")]) == "k2"
    assert key_from_headers([("authorization", "Basic abc")]) is None
    assert key_from_headers([("authorization", "Bearer k2"), ("x-api-key", "k1")]) == "k1"
    assert key_from_headers([("x-api-key", " "), ("authorization", "Bearer k2")]) == "k2"
    assert key_from_headers([]) is None


def test_keys_come_from_the_environment_and_stay_secret(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GRASPOSE_API_KEYS", API_KEYS)
    monkeypatch.setenv("GRASPOSE_REDIS_PASSWORD", "redis-secret-123")
    s = Settings()
    assert s.api_keys is not None and s.api_keys.get_secret_value() == API_KEYS
    shown = repr(s) + str(s) + s.model_dump_json()
    for secret in (KEY_A, KEY_B, "redis-secret-123"):
        assert secret not in shown
    monkeypatch.setenv("GRASPOSE_API_KEYS", "")  # compose's ${GRASPOSE_API_KEYS:-}
    assert Settings().api_keys is None
    monkeypatch.setenv("GRASPOSE_API_KEYS", "cellA=short")
    with pytest.raises(ValidationError, match="at least 16") as info:
        Settings()
    assert "short" not in str(info.value).replace("at least", "")


# ------------------------------------------------------------------- stack


@dataclass
class Stack:
    http: httpx.AsyncClient
    service: PoseService
    grpc_port: int
    redis: RedisServer


@pytest.fixture(scope="module")
async def stack(redis_server: RedisServer) -> AsyncIterator[Stack]:
    redis_server.command("FLUSHALL")
    settings = Settings(
        redis_url=redis_server.url,
        api_keys=API_KEYS,  # type: ignore[arg-type]  # pydantic coerces str -> SecretStr
        grpc_port=0,
        calibration_max_stream_samples=5,
    )
    app = create_app(settings)
    attach_to_app(app, settings)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as http:
            yield Stack(http, app.state.service, app.state.grpc_port, redis_server)


def as_cell(key: str) -> dict[str, str]:
    return {"X-API-Key": key}


def assert_unauthorized(r: httpx.Response) -> None:
    assert r.status_code == 401, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    assert r.headers["www-authenticate"].startswith("Bearer")
    problem = r.json()
    assert problem["field"] == "X-API-Key" and problem["type"].endswith(":unauthorized")


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("POST", "/v1/poses"),
        ("POST", "/v1/poses:render"),
        ("POST", "/v1/grasps:simulate"),
        ("POST", "/v1/calibrations"),
        ("POST", "/v1/orientations"),
        ("PUT", "/v1/hands/h"),
        ("GET", "/v1/hands/h"),
        ("DELETE", "/v1/hands/h"),
        ("PUT", "/v1/objects/o"),
        ("GET", "/v1/objects/o"),
        ("DELETE", "/v1/objects/o"),
        ("GET", "/v1/memory/stats"),
        ("DELETE", "/v1/memory/hands/h"),
    ],
)
async def test_every_v1_route_needs_a_valid_key(stack: Stack, method: str, path: str) -> None:
    body = {} if method in ("POST", "PUT") else None
    for headers in ({}, as_cell("not-a-key-of-any-cell"), {"Authorization": "Basic eDp5"}):
        r = await stack.http.request(method, path, json=body, headers=headers)
        assert_unauthorized(r)


async def test_probes_stay_open(stack: Stack) -> None:
    for path in ("/healthz", "/readyz", "/metrics"):
        assert (await stack.http.get(path)).status_code == 200


async def test_bearer_token_is_accepted(stack: Stack) -> None:
    r = await stack.http.get("/v1/memory/stats", headers={"Authorization": f"Bearer {KEY_B}"})
    assert r.status_code == 200, r.text


async def test_registry_is_per_cell(stack: Stack) -> None:
    http = stack.http
    r = await http.put("/v1/hands/gripper", json=HAND, headers=as_cell(KEY_A))
    assert r.status_code == 200, r.text
    # Cell B does not see cell A's hand, and cannot delete it.
    r = await http.get("/v1/hands/gripper", headers=as_cell(KEY_B))
    assert r.status_code == 404, r.text
    assert (await http.delete("/v1/hands/gripper", headers=as_cell(KEY_B))).status_code == 404
    # A rotated key of cell A is the same cell.
    r = await http.get("/v1/hands/gripper", headers=as_cell(KEY_A2))
    assert r.status_code == 200 and r.json()["id"] == "gripper"
    # Cell B registers its own "gripper" (another shape); cell A's is untouched.
    other = {**HAND, "palm": {**HAND["palm"], "width": 0.03}}
    r = await http.put("/v1/hands/gripper", json=other, headers=as_cell(KEY_B))
    assert r.status_code == 200
    got_a = (await http.get("/v1/hands/gripper", headers=as_cell(KEY_A))).json()
    got_b = (await http.get("/v1/hands/gripper", headers=as_cell(KEY_B))).json()
    assert got_a["palm"]["width"] == HAND["palm"]["width"]
    assert got_b["palm"]["width"] == 0.03 and got_a["fingerprint"] != got_b["fingerprint"]
    # Objects too; a pose request naming cell A's object from cell B is a 404 naming the field.
    r = await http.put("/v1/objects/wedge", json=WEDGE, headers=as_cell(KEY_A))
    assert r.status_code == 200, r.text
    body = pose_request(WEDGE, POSES[0])
    del body["objects"]
    body["object_ids"] = ["wedge"]
    r = await http.post("/v1/poses", json=body, headers=as_cell(KEY_B))
    assert r.status_code == 404 and r.json()["field"] == "object_ids[0]", r.text
    r = await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))
    assert r.status_code == 200 and r.json()["candidates"], r.text
    # In the store, every registered id carries its cell.
    keys = {k.decode() for k in _keys(stack.redis, "gp:reg:*")}
    assert {"gp:reg:hand:cellA/gripper", "gp:reg:hand:cellB/gripper"} <= keys
    assert "gp:reg:object:cellA/wedge" in keys and not any(k.endswith(":gripper") for k in keys)


def _keys(redis: RedisServer, pattern: str) -> list[bytes]:
    raw = redis.command("KEYS", pattern)
    # A RESP array of bulk strings: *N, then $len / value pairs.
    lines = raw.split(b"\r\n")
    return [lines[i] for i in range(2, len(lines), 2) if lines[i]]


async def test_memory_is_per_cell(stack: Stack) -> None:
    http = stack.http
    body = pose_request(SQUARE, POSES[1])
    first_a = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))).json()
    again_a = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))).json()
    assert (first_a["source"], again_a["source"]) == ("solver", "memory")
    # Cell B asks the very same question: it cannot read cell A's entry, it solves.
    first_b = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_B))).json()
    assert first_b["source"] == "solver"
    assert first_b["candidates"] == first_a["candidates"]
    # Every memory key lives under its cell's namespace.
    mem = [k.decode() for k in _keys(stack.redis, "gp:{*}:m:*")]
    assert mem and all(k.startswith(("gp:{cellA.", "gp:{cellB.")) for k in mem), mem
    # Cell B clearing "its" memory of this hand leaves cell A's answers in place.
    hand_fp = (await http.put("/v1/hands/h2", json=HAND, headers=as_cell(KEY_B))).json()
    r = await http.delete(f"/v1/memory/hands/{hand_fp['fingerprint']}", headers=as_cell(KEY_B))
    assert r.status_code == 200 and r.json()["namespace"].startswith("cellB.")
    assert r.json()["removed_keys"] > 0
    still_a = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))).json()
    assert still_a["source"] == "memory"
    again_b = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_B))).json()
    assert again_b["source"] == "solver"


async def test_a_cell_cannot_poison_another(stack: Stack) -> None:
    """Cell B asks the identical question, then its entries are forged: cell A's keys, values
    and answers do not change (two cells' key spaces are disjoint even for one request)."""
    http = stack.http
    body = pose_request(SQUARE, POSES[2])
    truth = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))).json()
    req = parse_pose_request(body)
    key_a, key_b = (memory_key(req, Cell(c)) for c in ("cellA", "cellB"))
    assert key_a.key.startswith("gp:{cellA.") and key_a.key != key_b.key
    values_a = [stack.redis.command("GET", key_a.key)]
    assert all(v.startswith(b"$") and v != b"$-1\r\n" for v in values_a)  # stored
    r = await http.post("/v1/poses", json=body, headers=as_cell(KEY_B))
    assert r.status_code == 200 and r.json()["source"] == "solver"
    # Cell B's entries for this very request, replaced by a wrong answer.
    wrong = {"kind": "vertex_on_palm", "vertex": 0, "face": "inner"}
    forged_triple = (wrong, {**wrong, "vertex": 1}, {**wrong, "vertex": 2})
    forged = MemoryEntry(
        context=key_b.context,
        verified=(StoredConfiguration("square", (wrong,), (forged_triple,)),),
        complete=True,
        created=1.0,
    )
    assert stack.redis.command("SET", key_b.key, encode_entry(forged).decode()) == b"+OK\r\n"
    assert [stack.redis.command("GET", key_a.key)] == values_a
    hit = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))).json()
    assert hit["source"] == "memory" and same_poses(hit, truth)


def same_poses(a: dict[str, Any], b: dict[str, Any], tol: float = 1e-9) -> bool:
    def poses(d: dict[str, Any]) -> list[tuple[str, float, float, float]]:
        return sorted(
            (c["object_id"], c["pose"]["x"], c["pose"]["y"], c["pose"]["theta"])
            for c in d["candidates"]
        )

    pa, pb = poses(a), poses(b)
    return len(pa) == len(pb) > 0 and all(
        x[0] == y[0] and all(abs(u - v) <= tol for u, v in zip(x[1:], y[1:], strict=True))
        for x, y in zip(pa, pb, strict=True)
    )


# -------------------------------------------------------------------- gRPC


async def test_grpc_needs_a_key_and_confines_the_cell(stack: Stack) -> None:
    target = f"127.0.0.1:{stack.grpc_port}"
    body = pose_request(SQUARE, POSES[3])
    anonymous = AsyncGrpcClient(target, deadline_s=20.0, api_key="")
    try:
        with pytest.raises(GrasposeClientError) as info:
            await anonymous.poses(body)
        assert info.value.code == "UNAUTHENTICATED" and info.value.field == "x-api-key"
    finally:
        await anonymous.close()
    async with AsyncGrpcClient(target, deadline_s=20.0, api_key=KEY_A) as a:
        first = await a.poses(body)
        assert first["source"] == "solver" and first["candidates"]
        assert (await a.poses(body))["source"] == "memory"
    async with AsyncGrpcClient(target, deadline_s=20.0, api_key=KEY_B) as b:
        assert (await b.poses(body))["source"] == "solver"  # not cell A's entry
        by_id = {k: v for k, v in body.items() if k != "hand"}
        r = await stack.http.put("/v1/hands/only-a", json=HAND, headers=as_cell(KEY_A))
        assert r.status_code == 200
        with pytest.raises(GrasposeClientError) as info:
            await b.poses(by_id | {"hand_id": "only-a"})
        assert info.value.code == "NOT_FOUND" and info.value.field == "hand_id"


async def test_grpc_stream_needs_a_key(stack: Stack) -> None:
    channel = grpc.aio.insecure_channel(f"127.0.0.1:{stack.grpc_port}")
    try:
        client = AsyncGrpcClient(transport=channel, deadline_s=10.0, api_key="")
        with pytest.raises(GrasposeClientError) as info:
            async for _ in client.stream_calibration(_samples(2), _calibration_settings()):
                pass
        assert info.value.code == "UNAUTHENTICATED"
    finally:
        await channel.close()


def _calibration_settings() -> dict[str, Any]:
    return {"method": "lm"}


def _samples(n: int) -> list[dict[str, Any]]:
    from graspose.core.calibration.wrench_sim import simulate_wrenches

    request, _ = simulate_wrenches(3, n, seed=3)
    samples: list[dict[str, Any]] = request["samples"]
    return samples


async def test_stream_length_is_limited(stack: Stack) -> None:
    """calibration_max_stream_samples=5: the sixth sample ends the stream, naming it."""
    async with AsyncGrpcClient(
        f"127.0.0.1:{stack.grpc_port}", deadline_s=20.0, api_key=KEY_A
    ) as client:
        estimates = [
            e async for e in client.stream_calibration(_samples(5), _calibration_settings())
        ]
        assert estimates[-1]["final"] and estimates[-1]["samples_seen"] == 5
        with pytest.raises(GrasposeClientError) as info:
            async for _ in client.stream_calibration(_samples(6), _calibration_settings()):
                pass
        assert info.value.code == "RESOURCE_EXHAUSTED" and info.value.field == "samples[5]"


async def test_rest_client_sends_its_key(stack: Stack) -> None:
    transport = httpx.ASGITransport(app=stack.http._transport.app)  # type: ignore[attr-defined]
    async with AsyncRestClient("http://graspose", transport=transport, api_key=KEY_B) as c:
        stats = await c.request("GET", "/v1/memory/stats")
        assert "hits" in stats
    async with AsyncRestClient("http://graspose", transport=transport, api_key="") as c:
        with pytest.raises(GrasposeClientError) as info:
            await c.request("GET", "/v1/memory/stats")
        assert info.value.status == 401 and info.value.field == "X-API-Key"


async def test_other_routes_resolve_ids_in_the_callers_cell(stack: Stack) -> None:
    """simulate, render and memory clearing by id see only the caller's own registrations."""
    http = stack.http
    assert (
        await http.put("/v1/hands/a-only", json=HAND, headers=as_cell(KEY_A))
    ).status_code == 200
    put = await http.put("/v1/objects/square", json=SQUARE, headers=as_cell(KEY_A))
    assert put.status_code == 200
    x, y, theta = POSES[0]
    sim = {"hand_id": "a-only", "object_id": "square", "pose": {"x": x, "y": y, "theta": theta}}
    assert (
        await http.post("/v1/grasps:simulate", json=sim, headers=as_cell(KEY_A))
    ).status_code == 200
    r = await http.post("/v1/grasps:simulate", json=sim, headers=as_cell(KEY_B))
    assert r.status_code == 404 and r.json()["field"] == "hand_id"
    body = {k: v for k, v in pose_request(SQUARE, POSES[0]).items() if k != "hand"}
    body["hand_id"] = "a-only"
    ok = await http.post("/v1/poses:render", json=body, headers=as_cell(KEY_A))
    assert ok.status_code == 200 and ok.headers["content-type"].startswith("image/svg+xml")
    r = await http.post("/v1/poses:render", json=body, headers=as_cell(KEY_B))
    assert r.status_code == 404 and r.json()["field"] == "hand_id"
    # Clearing "a-only" by id from cell B: unknown there; cell A's memory is kept.
    assert (await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))).status_code == 200
    r = await http.delete("/v1/memory/hands/a-only", headers=as_cell(KEY_B))
    assert r.status_code == 404
    again = (await http.post("/v1/poses", json=body, headers=as_cell(KEY_A))).json()
    assert again["source"] == "memory"
