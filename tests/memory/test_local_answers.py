"""A replica keeps its recent complete answers in process, by exact reading and options
(``memory_local_answers``), and serves a repeat from them: no re-solve, no store round trip."""

from __future__ import annotations

import copy
from typing import Any

import httpx
import pytest

from graspose.app.settings import Settings
from memory_store import StoreUnavailableError
from support.service_fixtures import POSES, SQUARE, pose_request, rest_in_process, without_timing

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
