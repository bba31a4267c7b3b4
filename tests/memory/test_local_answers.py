"""A replica keeps its recent complete answers in process, by exact reading and options
(``memory_local_answers``), and serves a repeat from them: no re-solve, no store round trip."""

from __future__ import annotations

import copy
import json
from typing import Any

import httpx
import pytest

from graspose.app.settings import Settings
from memory_store import StoreUnavailableError
from support.service_fixtures import (
    POSES,
    SQUARE,
    pose_request,
    rest_and_grpc,
    rest_in_process,
    without_timing,
)

pytestmark = pytest.mark.anyio


async def post(client: httpx.AsyncClient, body: dict[str, Any]) -> dict[str, Any]:
    r = await client.post("/v1/poses", json=body)
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


async def stats(client: httpx.AsyncClient) -> dict[str, Any]:
    out: dict[str, Any] = (await client.get("/v1/memory/stats")).json()
    return out


def forbid_resolving(service: Any) -> None:
    def fail(*args: Any) -> Any:
        raise AssertionError("re-solved a stored entry")

    service._resolve_fn = fail


async def test_a_repeat_is_the_kept_answer_without_the_store() -> None:
    async with rest_in_process() as (app, client):
        service = app.state.service
        body = pose_request(SQUARE, POSES[1])
        first = await post(client, body)
        assert first["source"] == "solver" and first["candidates"]
        forbid_resolving(service)

        async def store_down(*args: Any) -> Any:
            raise StoreUnavailableError("down")

        service.store.get_entries = store_down  # Redis gone: the kept answer still serves
        again = await post(client, body)
        assert again["source"] == "memory"
        assert without_timing(again, "source") == without_timing(first, "source")
        s = await stats(client)
        assert (s["local_hits"], s["local_answers"], s["solver_calls"]) == (1, 1, 1)


async def test_other_options_or_a_cleared_hand_are_not_served_from_it() -> None:
    async with rest_in_process() as (_, client):
        body = pose_request(SQUARE, POSES[2])
        first = await post(client, body)
        # a prior ranks the same poses otherwise: the store's entry is re-solved and ranked
        with_prior = copy.deepcopy(body)
        pose = first["candidates"][0]["pose"]
        with_prior["options"]["prior"] = {
            "mean": pose,
            "covariance": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 0.07]],
        }
        ranked = await post(client, with_prior)
        assert ranked["source"] == "memory"
        s = await stats(client)
        assert (s["local_hits"], s["local_answers"]) == (0, 2)  # the plain and the ranked one
        r = await client.delete(f"/v1/memory/hands/{body_fingerprint(body)}")
        assert r.status_code == 200
        assert (await stats(client))["local_answers"] == 0
        assert (await post(client, body))["source"] == "solver"


def body_fingerprint(body: dict[str, Any]) -> str:
    from graspose.app.memory import hand_fingerprint
    from graspose.wire_json import parse_pose_request

    return hand_fingerprint(parse_pose_request(body).hand)


async def test_kept_answers_are_bounded_and_can_be_turned_off() -> None:
    async with rest_in_process(Settings(memory_local_answers=2)) as (_, client):
        bodies = [pose_request(SQUARE, p) for p in POSES[:3]]
        for b in bodies:
            await post(client, b)
        assert (await stats(client))["local_answers"] == 2
        assert (await post(client, bodies[0]))["source"] == "memory"  # from the store
        assert (await stats(client))["local_hits"] == 0  # the oldest was evicted
        assert (await post(client, bodies[2]))["source"] == "memory"
        assert (await stats(client))["local_hits"] == 1
    async with rest_in_process(Settings(memory_local_answers=0)) as (_, client):
        body = pose_request(SQUARE, POSES[0])
        await post(client, body)
        assert (await post(client, body))["source"] == "memory"
        s = await stats(client)
        assert (s["local_hits"], s["local_answers"], s["hits"]) == (0, 0, 1)


async def test_an_incomplete_answer_is_not_kept() -> None:
    async with rest_in_process() as (_, client):
        body = pose_request(SQUARE, POSES[3])
        body["options"]["max_nodes"] = 1  # the search is cut: the answer is incomplete
        first = await post(client, body)
        assert not first["complete"]
        assert (await post(client, body))["source"] == "solver"
        assert (await stats(client))["local_answers"] == 0


# ------------------------------------------------- a repeated body, answered from its bytes


async def post_raw(
    client: httpx.AsyncClient, raw: bytes, headers: dict[str, str] | None = None
) -> httpx.Response:
    r = await client.post(
        "/v1/poses", content=raw, headers={"content-type": "application/json", **(headers or {})}
    )
    assert r.status_code == 200, r.text
    return r


def forbid_parsing(service: Any) -> None:
    async def fail(*args: Any) -> Any:
        raise AssertionError("parsed a repeated body")

    service._parse_with_references = fail  # the pose requests' one parse


def allow_parsing(service: Any) -> None:
    del service._parse_with_references


async def test_a_repeated_body_gets_the_bytes_of_its_kept_answer_unparsed() -> None:
    async with rest_in_process() as (app, client):
        service = app.state.service
        raw = json.dumps(pose_request(SQUARE, POSES[1])).encode()
        first = (await post_raw(client, raw)).json()
        assert first["source"] == "solver"
        second = await post_raw(client, raw)  # a kept answer, parsed: the body is tied to it
        assert second.json()["source"] == "memory"
        forbid_parsing(service)
        forbid_resolving(service)
        third = await post_raw(client, raw)
        assert third.content == second.content
        assert third.headers["content-type"] == "application/json"
        s = await stats(client)
        assert (s["hits"], s["local_hits"], s["solver_calls"]) == (2, 2, 1)
        # the same request written otherwise is parsed (and answered alike)
        spaced = json.dumps(json.loads(raw), indent=1).encode()
        with pytest.raises(AssertionError, match="parsed a repeated body"):
            await post_raw(client, spaced)


async def test_a_cleared_hand_or_an_evicted_answer_ends_the_tie() -> None:
    async with rest_in_process(Settings(memory_local_answers=1)) as (_, client):
        body = pose_request(SQUARE, POSES[2])
        raw = json.dumps(body).encode()
        for _ in range(2):
            await post_raw(client, raw)
        r = await client.delete(f"/v1/memory/hands/{body_fingerprint(body)}")
        assert r.status_code == 200
        assert (await post_raw(client, raw)).json()["source"] == "solver"
        await post_raw(client, raw)  # tied again
        other = json.dumps(pose_request(SQUARE, POSES[3])).encode()
        await post_raw(client, other)  # evicts the one kept answer
        hits = (await stats(client))["local_hits"]
        assert (await post_raw(client, raw)).json()["source"] == "memory"  # the store's entry
        assert (await stats(client))["local_hits"] == hits


async def test_a_body_naming_registered_models_is_tied_to_them() -> None:
    """A registration may change under the same id: the registry is read for every repeat,
    and a model that is not the one answered with sends the body to the parser."""
    async with rest_in_process() as (app, client):
        service = app.state.service
        body = pose_request(SQUARE, POSES[1])
        hand, part = body.pop("hand"), body.pop("objects")[0]
        assert (await client.put("/v1/hands/gripper", json=hand)).status_code == 200
        oid = part["id"]
        assert (await client.put(f"/v1/objects/{oid}", json=part)).status_code == 200
        raw = json.dumps({**body, "hand_id": "gripper", "object_ids": [oid]}).encode()
        answers = [(await post_raw(client, raw)).json() for _ in range(2)]
        assert [a["source"] for a in answers] == ["solver", "memory"]
        forbid_parsing(service)
        assert (await post_raw(client, raw)).json() == answers[1]  # from the bytes
        # another part under the same id: parsed and solved afresh
        wider = copy.deepcopy(part)
        wider["vertices"] = [[1.25 * x, 1.25 * y] for x, y in part["vertices"]]
        assert (await client.put(f"/v1/objects/{oid}", json=wider)).status_code == 200
        with pytest.raises(AssertionError, match="parsed a repeated body"):
            await post_raw(client, raw)
        allow_parsing(service)
        again = (await post_raw(client, raw)).json()
        assert again["source"] == "solver"
        # another hand under the same id too
        await post_raw(client, raw)  # a kept answer: tied again
        narrower = copy.deepcopy(hand)
        narrower["palm"]["width"] = hand["palm"]["width"] * 0.5
        assert (await client.put("/v1/hands/gripper", json=narrower)).status_code == 200
        assert (await post_raw(client, raw)).json()["source"] == "solver"


async def test_a_cell_never_gets_another_cell_s_bytes() -> None:
    keys = "cellA=cell-a-key-0123456789,cellB=cell-b-key-9876543210"
    settings = Settings(api_keys=keys)  # type: ignore[arg-type]  # coerced to SecretStr
    async with rest_in_process(settings) as (_, client):
        raw = json.dumps(pose_request(SQUARE, POSES[1])).encode()
        a = {"x-api-key": "cell-a-key-0123456789"}
        b = {"x-api-key": "cell-b-key-9876543210"}
        for _ in range(3):
            await post_raw(client, raw, a)
        assert (await post_raw(client, raw, b)).json()["source"] == "solver"
        wrong = {"content-type": "application/json", "x-api-key": "wrong-key-00000"}
        r = await client.post("/v1/poses", content=raw, headers=wrong)
        assert r.status_code == 401


async def test_exact_mode_is_never_answered_from_the_bytes() -> None:
    async with rest_in_process() as (_, client):
        body = pose_request(SQUARE, POSES[1])
        body["options"]["mode"] = "exact"
        raw = json.dumps(body).encode()
        sources = [(await post_raw(client, raw)).json()["source"] for _ in range(3)]
        assert sources == ["solver"] * 3
        assert (await stats(client))["solver_calls"] == 3


async def test_a_repeated_grpc_request_gets_its_kept_answer_unconverted() -> None:
    async with rest_and_grpc() as stack:
        service = stack.app.state.service
        body = pose_request(SQUARE, POSES[1])
        first = await stack.grpc.poses(body)
        second = await stack.grpc.poses(body)
        assert (first["source"], second["source"]) == ("solver", "memory")
        forbid_parsing(service)
        forbid_resolving(service)
        third = await stack.grpc.poses(body)
        assert third == second
        s = await stats(stack.rest)
        assert (s["hits"], s["local_hits"], s["solver_calls"]) == (2, 2, 1)
        # the same question over REST is another body: parsed, not given the protobuf bytes
        with pytest.raises(AssertionError, match="parsed a repeated body"):
            await post_raw(stack.rest, json.dumps(body).encode())


async def test_another_deadline_is_the_same_question() -> None:
    """A complete answer does not depend on the deadline it was found within (a gRPC call's
    own deadline caps the options' one, so a cell's calls give a new one each time)."""
    async with rest_in_process() as (_, client):
        body = pose_request(SQUARE, POSES[1])
        first = await post(client, body)
        assert first["complete"]
        for deadline in (900.0, 250.0):
            body["options"]["deadline_ms"] = deadline
            again = await post(client, body)
            assert again["source"] == "memory"
            assert without_timing(again, "source") == without_timing(first, "source")
        s = await stats(client)
        assert (s["local_hits"], s["local_answers"], s["solver_calls"]) == (2, 1, 1)
