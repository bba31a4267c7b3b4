"""A memory hit's re-solve (tens to hundreds of milliseconds: it ranks and traces families)
runs off the event loop, so health checks and other requests are answered meanwhile."""

from __future__ import annotations

import asyncio
import threading
from typing import Any

import pytest

from graspose.app.settings import Settings
from support.service_fixtures import SQUARE, pose_request, rest_in_process

pytestmark = pytest.mark.anyio


async def test_health_is_answered_while_a_hit_re_solves() -> None:
    # the hit is the store's entry re-solved (no answer kept in process)
    async with rest_in_process(Settings(memory_local_answers=0)) as (app, client):
        service = app.state.service
        body = pose_request(SQUARE, (0.001, 0.051, 0.25))
        first = (await client.post("/v1/poses", json=body)).json()
        assert first["source"] == "solver" and first["candidates"]

        real = service.resolve_fn
        started, release = threading.Event(), threading.Event()

        def slow_resolve(*args: Any) -> Any:
            started.set()
            # inline on the loop this would hold /healthz back for the whole wait
            release.wait(timeout=10.0)
            return real(*args)

        service._resolve_fn = slow_resolve
        hit = asyncio.create_task(client.post("/v1/poses", json=body))
        while not started.is_set():
            await asyncio.sleep(0.01)
        health = await asyncio.wait_for(client.get("/healthz"), timeout=5.0)
        assert health.status_code == 200
        assert not hit.done()  # the hit is still re-solving: the loop was not blocked
        release.set()
        answer = (await hit).json()
        assert answer["source"] == "memory"
        assert [c["pose"] for c in answer["candidates"]] == [c["pose"] for c in first["candidates"]]
