"""A reading no pose explains is searched once: its complete empty answer is kept under the
exact reading's key (issue 13), and only that reading, to the bit, is answered from it."""

from __future__ import annotations

import copy
import math
from typing import Any

import httpx
import pytest

from support.service_fixtures import SQUARE, pose_request, rest_in_process

pytestmark = pytest.mark.anyio


def unexplained() -> dict[str, Any]:
    """A valid body that no pose of the square explains (every torque flag flipped)."""
    body = pose_request(SQUARE, (0.001, 0.051, 0.25))
    body["torque_flags"] = [[not f for f in row] for row in body["torque_flags"]]
    return body


async def _answer(client: httpx.AsyncClient, body: dict[str, Any]) -> tuple[dict[str, Any], int]:
    r = await client.post("/v1/poses", json=body)
    assert r.status_code == 200, r.text
    calls = (await client.get("/v1/memory/stats")).json()["solver_calls"]
    return r.json(), calls


async def test_an_empty_answer_is_searched_once_per_exact_reading() -> None:
    async with rest_in_process() as (_, client):
        body = unexplained()
        first, calls = await _answer(client, body)
        assert first["candidates"] == [] and first["complete"] and first["source"] == "solver"
        again, calls_again = await _answer(client, body)
        assert calls_again == calls  # no search
        assert again["source"] == "memory"
        for key in ("candidates", "complete", "determinate", "ambiguous", "disambiguation"):
            assert again[key] == first[key], key

        # one ulp away is another reading: searched, not answered from the empty entry
        nudged = copy.deepcopy(body)
        q = nudged["joint_angles"][0][0]
        nudged["joint_angles"][0][0] = math.nextafter(q, math.inf)
        other, calls_other = await _answer(client, nudged)
        assert calls_other == calls + 1 and other["source"] == "solver"

        # a solvable reading in the same buckets is unaffected by the empty entry
        solvable = pose_request(SQUARE, (0.001, 0.051, 0.25))
        found, _ = await _answer(client, solvable)
        assert found["candidates"] and found["source"] == "solver"


async def test_an_exact_mode_request_stores_nothing() -> None:
    async with rest_in_process() as (_, client):
        body = unexplained()
        body["options"] = {"mode": "exact"}
        _, calls = await _answer(client, body)
        _, calls_again = await _answer(client, body)
        assert calls_again == calls + 1
