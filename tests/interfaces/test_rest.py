"""The REST API in process (httpx + ASGITransport, embedded store, a real solver pool)."""

from __future__ import annotations

import asyncio
import json
import math
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from graspose.app.memory import hand_fingerprint
from graspose.app.settings import Settings
from graspose.core.model import GraspReading, Pose
from graspose.core.simulation.grasp import simulate_grasp
from graspose.rest import create_app
from graspose.wire_json import (
    contact_to_dict,
    hand_from_dict,
    object_from_dict,
    parse_pose_request,
    result_to_dict,
)
from support.service_fixtures import HAND, POSES, SQUARE, WEDGE, pose_request, without_timing

pytestmark = pytest.mark.anyio
ROOT = Path(__file__).resolve().parents[2]
PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
async def client() -> AsyncIterator[httpx.AsyncClient]:
    app = create_app(Settings(max_body_bytes=1 << 20))
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as c:
            c.app = app  # type: ignore[attr-defined]
            yield c


def fresh_solve(body: dict[str, Any]) -> dict[str, Any]:
    """What the CLI answers for the same body: solve + result_to_dict."""
    from graspose.core.solver.search import solve

    req = parse_pose_request(body)
    return result_to_dict(solve(req.hand, req.objects, req.reading, req.options))


def poses_of(answer: dict[str, Any]) -> list[tuple[str, float, float, float]]:
    return sorted(
        (c["object_id"], c["pose"]["x"], c["pose"]["y"], c["pose"]["theta"])
        for c in answer["candidates"]
    )


def same_poses(a: dict[str, Any], b: dict[str, Any], tol: float = 1e-12) -> bool:
    pa, pb = poses_of(a), poses_of(b)
    return len(pa) == len(pb) and all(
        x[0] == y[0] and all(abs(u - v) <= tol for u, v in zip(x[1:], y[1:], strict=True))
        for x, y in zip(pa, pb, strict=True)
    )


def placed(vertices: list[list[float]], x: float, y: float, theta: float) -> set[tuple[float, ...]]:
    c, s = math.cos(theta), math.sin(theta)
    return {(round(c * u - s * v + x, 6), round(s * u + c * v + y, 6)) for u, v in vertices}


def assert_problem(r: httpx.Response, status: int, field: str | None = None) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM), r.headers
    p: dict[str, Any] = r.json()
    assert p["status"] == status and p["type"].startswith("urn:graspose:problem:")
    assert p["title"] and p["detail"]
    if field is not None:
        assert p.get("field") == field, p
    return p


async def stats(c: httpx.AsyncClient) -> dict[str, Any]:
    r = await c.get("/v1/memory/stats")
    assert r.status_code == 200
    out: dict[str, Any] = r.json()
    return out


# ------------------------------------------------------------------------ health


async def test_health_ready_metrics(client: httpx.AsyncClient) -> None:
    assert (await client.get("/healthz")).json() == {"status": "ok"}
    r = await client.get("/readyz")
    assert r.status_code == 200 and r.json()["detail"]["store"] == "embedded"
    await client.post("/v1/poses", json=pose_request())
    text = (await client.get("/metrics")).text
    for name in (
        "graspose_http_request_duration_seconds_bucket",
        "graspose_memory_lookups_total",
        "graspose_solver_seconds_bucket",
        "graspose_solver_calls_total",
        'route="/v1/poses"',
    ):
        assert name in text, name


def test_apps_have_their_own_metrics() -> None:
    a, b = create_app(Settings()), create_app(Settings())
    assert a.state.metrics.registry is not b.state.metrics.registry


def test_unknown_and_retired_variables_are_named() -> None:
    from graspose.app.settings import unknown_environment

    env = {
        "GRASPOSE_REDIS_URL": "redis://x",
        "GRASPOSE_API_KEY": "k",  # the clients'
        "GRASPOSE_REDIS_ULR": "redis://typo",
        "GRASPOSE_MEMORY_SCALES": "[0.01]",
        "PATH": "/bin",
    }
    warnings = unknown_environment(env)
    assert len(warnings) == 2
    assert warnings[0].startswith("ignoring GRASPOSE_MEMORY_SCALES: the memory answers exact")
    assert warnings[1].startswith("ignoring GRASPOSE_REDIS_ULR: no setting has this name")


def test_settings_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GRASPOSE_MAX_BODY_BYTES", "1234")
    monkeypatch.setenv("GRASPOSE_REDIS_URL", "redis://127.0.0.1:1/0")
    monkeypatch.setenv("GRASPOSE_PRECOMPUTED_MEMORIES", '["a.jsonl", "b.jsonl"]')
    s = Settings()
    assert (s.max_body_bytes, s.redis_url, s.precomputed_memories) == (
        1234,
        "redis://127.0.0.1:1/0",
        ("a.jsonl", "b.jsonl"),
    )
    assert Settings(port=9).port == 9  # explicit values win
    monkeypatch.setenv("GRASPOSE_MEMORY_TTL_S", "-1")
    with pytest.raises(ValueError):
        Settings()


# ------------------------------------------------------------------------- poses


@pytest.mark.parametrize("pose", POSES[:3])
async def test_poses_equal_the_solver_then_hit_memory(
    client: httpx.AsyncClient, pose: tuple[float, float, float]
) -> None:
    body = pose_request(SQUARE, pose, objects=[SQUARE, WEDGE])
    r = await client.post("/v1/poses", json=body)
    assert r.status_code == 200, r.text
    cold = r.json()
    assert cold["source"] == "solver"
    assert without_timing(cold) == without_timing(fresh_solve(body))
    r = await client.post("/v1/poses", json=body)
    warm = r.json()
    assert warm["source"] == "memory"
    # The same poses, exact to float rounding (scores and contact lists are the solver's).
    assert same_poses(warm, cold)
    assert warm["complete"] is True and warm["ambiguous"] == cold["ambiguous"]


async def test_hit_nearby_reading_is_resolved_exactly(client: httpx.AsyncClient) -> None:
    """A nearby placement lands in a coarse bucket: the hit is re-solved for its own angles."""
    from graspose.core.solver.search import solve

    base = (0.003, 0.052, 0.4)
    near = (0.003, 0.0521, 0.4005)
    b1 = pose_request(SQUARE, base)
    b2 = pose_request(SQUARE, near)
    assert (await client.post("/v1/poses", json=b1)).json()["source"] == "solver"
    r2 = (await client.post("/v1/poses", json=b2)).json()
    req = parse_pose_request(b2)
    fresh = solve(req.hand, req.objects, req.reading, req.options)
    if r2["source"] == "memory":
        # Every memory candidate places the object exactly where a fresh solve does
        # (compared as placed vertex sets: the square's symmetric poses are one candidate).
        fresh_sets = [
            placed(SQUARE["vertices"], c.pose.x, c.pose.y, c.pose.theta) for c in fresh.candidates
        ]
        for c in r2["candidates"]:
            assert placed(SQUARE["vertices"], **c["pose"]) in fresh_sets


async def test_concurrent_identical_misses_solve_once(client: httpx.AsyncClient) -> None:
    body = pose_request(SQUARE, POSES[3])
    # an earlier test's entry in a coarse bucket may hold for this reading: start cold
    fp = hand_fingerprint(parse_pose_request(body).hand)
    assert (await client.delete(f"/v1/memory/hands/{fp}")).status_code == 200
    before = (await stats(client))["solver_calls"]
    rs = await asyncio.gather(*(client.post("/v1/poses", json=body) for _ in range(8)))
    assert all(r.status_code == 200 for r in rs)
    answers = {json.dumps(r.json()["candidates"], sort_keys=True) for r in rs}
    assert len(answers) == 1
    after = await stats(client)
    assert after["solver_calls"] - before == 1
    assert after["singleflight_joined_local"] >= 1


async def test_a_joiner_with_another_prior_gets_its_own_ranking(
    client: httpx.AsyncClient,
) -> None:
    """The memory key leaves the prior out (it ranks, it does not find poses): requests that
    join one in-flight solve are each ranked with their own prior."""
    from graspose.cli import solve_request

    body = pose_request(WEDGE, (-0.003, 0.052, 0.4))
    fp = hand_fingerprint(parse_pose_request(body).hand)
    assert (await client.delete(f"/v1/memory/hands/{fp}")).status_code == 200
    cov = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 0.05]]
    bodies = [
        {**body, "options": {**body.get("options", {}), "prior": {"mean": mean, "covariance": cov}}}
        for mean in (
            {"x": -0.003, "y": 0.052, "theta": 0.4},
            {"x": 0.0, "y": 0.05, "theta": -2.0},
        )
    ] * 3
    rs = await asyncio.gather(*(client.post("/v1/poses", json=b) for b in bodies))
    for b, r in zip(bodies, rs, strict=True):
        assert r.status_code == 200, r.text
        expected = solve_request({**b, "options": {**b["options"], "mode": "exact"}})
        got = [(c["pose"], c["score"]) for c in r.json()["candidates"]]
        assert got == [(c["pose"], c["score"]) for c in expected["candidates"]]


async def test_corrupt_entry_is_ignored_and_rewritten(client: httpx.AsyncClient) -> None:
    from graspose.app.access import SHARED
    from graspose.app.memory import memory_key
    from memory_store import MemoryEntry, StoredConfiguration

    body = pose_request(WEDGE, (0.001, 0.05, 0.1))
    service = client.app.state.service  # type: ignore[attr-defined]
    key = memory_key(parse_pose_request(body), SHARED)
    contact: dict[str, str | int] = {"kind": "vertex_on_palm", "vertex": 60000}
    bogus = StoredConfiguration("wedge", (contact,), ((contact, contact, contact),))
    await service.store.put_entry(key.namespace, (key.key,), MemoryEntry(key.context, (bogus,)))
    before = await stats(client)
    r = (await client.post("/v1/poses", json=body)).json()
    assert r["source"] == "solver"
    assert without_timing(r) == without_timing(fresh_solve(body))
    after = await stats(client)
    assert after["solver_calls"] == before["solver_calls"] + 1
    assert after["stale"] + after["corrupt"] > before["stale"] + before["corrupt"]
    again = (await client.post("/v1/poses", json=body)).json()
    assert again["source"] == "memory"  # rewritten


# ---------------------------------------------------------------------- registry


async def test_registry_and_ids_only_requests(client: httpx.AsyncClient) -> None:
    r = await client.put("/v1/hands/cell-7", json=HAND)
    assert r.status_code == 200, r.text
    fp = r.json()["fingerprint"]
    assert len(fp) == 64 and r.json()["id"] == "cell-7"
    got = (await client.get("/v1/hands/cell-7")).json()
    assert got["fingerprint"] == fp and got["palm"] == HAND["palm"]
    vertices = SQUARE["vertices"]
    r = await client.put("/v1/objects/sq", json={"vertices": vertices})
    assert r.status_code == 200 and r.json()["id"] == "sq"
    assert (await client.get("/v1/objects/sq")).json()["vertices"] == vertices

    full = pose_request({"id": "sq", "vertices": vertices}, POSES[2])
    ids_only = {k: v for k, v in full.items() if k not in ("hand", "objects")}
    ids_only.update(hand_id="cell-7", object_ids=["sq"])
    r1 = (await client.post("/v1/poses", json=ids_only)).json()
    r2 = (await client.post("/v1/poses", json=full)).json()
    assert r1["source"] == "solver" and r2["source"] == "memory"  # one namespace, one memory
    assert same_poses(r1, r2)

    cleared = (await client.delete("/v1/memory/hands/cell-7")).json()
    assert cleared["namespace"] == fp and cleared["removed_keys"] >= 1
    assert (await client.post("/v1/poses", json=ids_only)).json()["source"] == "solver"
    cleared = (await client.delete(f"/v1/memory/hands/{fp}")).json()
    assert cleared["removed_keys"] >= 1

    assert (await client.delete("/v1/objects/sq")).status_code == 204
    assert_problem(await client.get("/v1/objects/sq"), 404)
    assert_problem(await client.post("/v1/poses", json=ids_only), 404, "object_ids[0]")
    assert (await client.delete("/v1/hands/cell-7")).status_code == 204
    assert_problem(await client.delete("/v1/hands/cell-7"), 404)
    assert_problem(await client.post("/v1/poses", json=ids_only), 404, "hand_id")
    assert_problem(await client.delete("/v1/memory/hands/nobody"), 404)


async def test_registry_rejects_bad_models(client: httpx.AsyncClient) -> None:
    cw = {"vertices": list(reversed(SQUARE["vertices"]))}
    assert_problem(await client.put("/v1/objects/cw", json=cw), 422, "vertices")
    assert_problem(
        await client.put("/v1/objects/a", json={"id": "b", "vertices": SQUARE["vertices"]}),
        422,
        "id",
    )
    bad_hand = json.loads(json.dumps(HAND))
    bad_hand["fingers"][0]["joint_limits"] = [[0.0, 1.0]]
    assert_problem(await client.put("/v1/hands/h", json=bad_hand), 422, "fingers[0].joint_limits")
    assert_problem(await client.put("/v1/hands/bad%20id", json=HAND), 422, "hand_id")


# -------------------------------------------------------------- simulate, render


async def test_simulate(client: httpx.AsyncClient) -> None:
    body = {"hand": HAND, "object": SQUARE, "pose": {"x": 0.0, "y": 0.05, "theta": 0.3}}
    r = await client.post("/v1/grasps:simulate", json=body)
    assert r.status_code == 200, r.text
    g = simulate_grasp(hand_from_dict(HAND), object_from_dict(SQUARE), Pose(0.0, 0.05, 0.3))
    out = r.json()
    assert out["joint_angles"] == [list(x) for x in g.joint_angles]
    assert out["torque_flags"] == [list(x) for x in g.torque_flags]
    assert out["contacts"] == [contact_to_dict(c) for c in g.contacts]
    assert out["palm_contact"] == g.palm_contact
    assert isinstance(GraspReading(g.joint_angles, g.torque_flags), GraspReading)
    overlap = {**body, "pose": {"x": -0.05, "y": 0.01, "theta": 0.0}}
    assert_problem(await client.post("/v1/grasps:simulate", json=overlap), 422, "pose")
    assert_problem(
        await client.post("/v1/grasps:simulate", json={"hand": HAND, "pose": body["pose"]}),
        422,
        "object",
    )


async def test_render(client: httpx.AsyncClient) -> None:
    r = await client.post("/v1/poses:render", json=pose_request())
    if r.status_code == 501:
        pytest.skip("renderer not available")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("image/svg+xml")
    assert "<svg" in r.text


# ------------------------------------------------------------------- error paths


def _post_raw(client: httpx.AsyncClient, content: bytes, ctype: str = "application/json") -> Any:
    return client.post("/v1/poses", content=content, headers={"content-type": ctype})


async def test_bad_json_and_non_finite_literals(client: httpx.AsyncClient) -> None:
    assert_problem(await _post_raw(client, b'{"hand": '), 400, "body")
    good = json.dumps(pose_request())
    for literal in ("NaN", "Infinity", "-Infinity"):
        raw = good.replace(
            '"torque_flags"', f'"palm_contact": null, "x": {literal}, "torque_flags"', 1
        )
        p = assert_problem(await _post_raw(client, raw.encode()), 400, "body")
        assert literal.lstrip("-") in p["detail"]
    big = good.replace("[[", "[[1e999, ", 1)  # overflows to inf
    assert_problem(await _post_raw(client, big.encode()), 422)
    assert_problem(await _post_raw(client, b"[1, 2]"), 422)
    assert_problem(await _post_raw(client, b""), 422)
    assert_problem(await _post_raw(client, good.encode(), "text/plain"), 415, "content-type")


async def test_schema_and_domain_errors_name_the_field(client: httpx.AsyncClient) -> None:
    body = pose_request()
    cases: list[tuple[dict[str, Any], str]] = [
        ({**body, "surprise": 1}, "surprise"),
        ({**body, "joint_angles": [[0.1, 0.2]]}, "joint_angles"),
        ({**body, "joint_angles": [[0.1], [0.2, 0.3]]}, "joint_angles[0]"),
        ({**body, "joint_angles": [["0.1", 0.2], [0.1, 0.2]]}, "joint_angles[0][0]"),
        ({**body, "torque_flags": [[1, True], [True, True]]}, "torque_flags[0][0]"),
        ({**body, "joint_angles": [[3.0, 0.2], [0.1, 0.2]]}, "joint_angles[0][0]"),
        ({**body, "options": {"joint_noise": -1}}, "options.joint_noise"),
        ({**body, "options": {"bogus": 1}}, "options.bogus"),
        ({k: v for k, v in body.items() if k != "hand"}, "hand"),
        ({k: v for k, v in body.items() if k != "objects"}, "objects"),
        ({**body, "hand_id": "x"}, "hand_id"),
        (
            {**body, "objects": [{"id": "t", "vertices": [[0, 0], [1, 1], [2, 2]]}]},
            "objects[0].vertices",
        ),
        ({**body, "objects": [SQUARE, SQUARE]}, "objects"),
    ]
    for payload, field in cases:
        r = await client.post("/v1/poses", json=payload)
        p = assert_problem(r, 422, field)
        if r.json()["type"].endswith("validation-error"):
            assert p["errors"] and p["errors"][0]["field"] == field


async def test_body_too_large_and_unknown_routes(client: httpx.AsyncClient) -> None:
    body = pose_request()
    body["hand"] = {**HAND, "pad": "x" * (1 << 20)}
    assert_problem(await client.post("/v1/poses", json=body), 413, "body")

    # chunked (no content-length): still bounded
    async def chunks() -> AsyncIterator[bytes]:
        for _ in range(20):
            yield b" " * 65536

    r = await client.post(
        "/v1/poses", content=chunks(), headers={"content-type": "application/json"}
    )
    assert_problem(r, 413)
    assert_problem(await client.get("/v1/nothing"), 404)
    assert_problem(await client.get("/v1/poses"), 405)


async def test_no_500_for_fuzzed_bodies(client: httpx.AsyncClient) -> None:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    base = pose_request()
    json_values = st.recursive(
        st.none()
        | st.booleans()
        | st.integers()
        | st.floats(allow_nan=False, allow_infinity=False)
        | st.text(max_size=5),
        lambda children: (
            st.lists(children, max_size=3)
            | st.dictionaries(st.text(max_size=5), children, max_size=3)
        ),
        max_leaves=10,
    )
    keys = st.sampled_from([*sorted(base), "options", "link_contacts", "palm_contact", "hand_id"])
    seen: list[int] = []

    @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
    @given(key=keys, value=json_values)
    def run(key: str, value: Any) -> None:
        payload = {**base, key: value}
        r = asyncio.run_coroutine_threadsafe(client.post("/v1/poses", json=payload), loop).result(
            60
        )
        seen.append(r.status_code)
        assert r.status_code < 500, r.text

    loop = asyncio.get_running_loop()
    await asyncio.to_thread(run)
    assert seen


# ----------------------------------------------------------------------- openapi


def test_openapi_yaml_is_up_to_date() -> None:
    sys.path.insert(0, str(ROOT / "scripts"))
    from gen_openapi import render_openapi

    committed = (ROOT / "openapi.yaml").read_text()
    assert committed == render_openapi(), "openapi.yaml drifted: run python scripts/gen_openapi.py"
