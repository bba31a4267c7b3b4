"""options.mode end to end: exact searches, memory remembers, precomputed / interpolate
answer from a built object-space memory (REST and CLI), each saying so in ``source``."""

from __future__ import annotations

import json
import math
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from graspose.app.settings import Settings
from graspose.cli import main
from graspose.core.errors import InvalidInputError
from graspose.core.memory.grid import workspace_grid
from graspose.core.memory.interpolation import group_by_configuration
from graspose.core.memory.precomputed import build_object_space_memory
from graspose.core.model import Pose
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.rest import create_app
from graspose.wire_json import hand_from_dict, hand_to_dict, object_from_dict, reading_to_dict
from memory_store.object_space_file import memory_lines, read_memory_file, write_memory_file
from support import refsim
from support.service_fixtures import without_timing

pytestmark = pytest.mark.anyio
ROOT = Path(__file__).resolve().parents[2]
HAND = hand_from_dict(json.loads((ROOT / "examples/hands/two_finger_two_link.json").read_text()))
OBJ = object_from_dict(json.loads((ROOT / "examples/objects/pentagon.json").read_text()))


@pytest.fixture(scope="module")
def memory_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    memory = build_object_space_memory(
        HAND, [OBJ], workspace_grid(HAND, 0.01, math.pi / 6), chunk_size=128
    )
    path = tmp_path_factory.mktemp("memory") / "pentagon.jsonl"
    write_memory_file(memory, path)
    # an entry inside the most common contact configuration (well sampled for interpolation)
    groups = group_by_configuration(memory.entries)
    determinate = [[i for i in g if memory.entries[i].triple is not None] for g in groups.values()]
    members = max(determinate, key=len)
    entry = memory.entries[members[len(members) // 2]]
    return path, entry


def _body(entry: Any, mode: str) -> dict[str, Any]:
    return {
        "hand": hand_to_dict(HAND),
        "objects": [{"id": OBJ.id, "vertices": [list(v) for v in OBJ.vertices]}],
        **{k: v for k, v in reading_to_dict(entry.reading()).items() if v is not None},
        "options": {"mode": mode},
    }


@pytest.fixture(scope="module")
async def client(memory_file: tuple[Path, Any]) -> AsyncIterator[httpx.AsyncClient]:
    app = create_app(Settings(precomputed_memories=(str(memory_file[0]),)))
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as c:
            yield c


def _found(answer: dict[str, Any], pose: Pose) -> bool:
    return any(pose_equivalent(OBJ, Pose(**c["pose"]), pose, 1e-7) for c in answer["candidates"])


@pytest.mark.parametrize(
    ("mode", "source"),
    [("exact", "solver"), ("precomputed", "precomputed"), ("interpolate", "interpolate")],
)
async def test_each_mode_answers_with_its_source(
    client: httpx.AsyncClient, memory_file: tuple[Path, Any], mode: str, source: str
) -> None:
    entry = memory_file[1]
    r = await client.post("/v1/poses", json=_body(entry, mode))
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["source"] == source
    assert _found(answer, entry.pose)
    # The object-space memories verify every pose but cannot show that no other pose is
    # consistent: they say so, and never claim a complete answer.
    approximate = any(w.startswith("approximate:") for w in answer.get("warnings", []))
    assert answer["complete"] is (mode == "exact")
    assert approximate is (mode != "exact")


async def test_exact_never_reads_the_memory_and_memory_remembers(
    client: httpx.AsyncClient, memory_file: tuple[Path, Any]
) -> None:
    entry = memory_file[1]
    first = (await client.post("/v1/poses", json=_body(entry, "memory"))).json()
    second = (await client.post("/v1/poses", json=_body(entry, "memory"))).json()
    exact = (await client.post("/v1/poses", json=_body(entry, "exact"))).json()
    assert first["source"] == "solver" and second["source"] == "memory"
    assert exact["source"] == "solver"


async def test_precomputed_for_a_hand_without_memory_is_a_clear_error(
    client: httpx.AsyncClient, memory_file: tuple[Path, Any]
) -> None:
    body = _body(memory_file[1], "precomputed")
    body["hand"]["palm"]["width"] = 0.03  # another hand
    r = await client.post("/v1/poses", json=body)
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["field"] == "options.mode"


def test_cli_solve_with_a_memory_file(
    memory_file: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, entry = memory_file
    req = tmp_path / "req.json"
    req.write_text(json.dumps(_body(entry, "precomputed")))
    assert main(["solve", str(req), "--memory", str(path)]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["source"] == "precomputed" and _found(answer, entry.pose)
    assert main(["solve", str(req)]) == 1
    assert json.loads(capsys.readouterr().out)["error"]["field"] == "options.mode"


def test_object_space_memory_round_trips_through_redis(
    memory_file: tuple[Path, Any], redis_server: Any
) -> None:
    from memory_store.object_space import load_memory, save_to_redis

    path, _entry = memory_file
    memory = read_memory_file(path)
    url = f"redis://127.0.0.1:{redis_server.port}/0"
    assert save_to_redis(memory, url, "two-link-pentagon") > 0
    again = load_memory(f"{url}#two-link-pentagon")
    assert memory_lines(again) == memory_lines(memory)
    with pytest.raises(InvalidInputError):
        load_memory(f"{url}#absent")


async def test_service_loads_a_memory_from_redis(
    memory_file: tuple[Path, Any], redis_server: Any
) -> None:
    from memory_store.object_space import save_to_redis

    path, entry = memory_file
    url = f"redis://127.0.0.1:{redis_server.port}/0"
    save_to_redis(read_memory_file(path), url, "shared")
    app = create_app(Settings(precomputed_memories=(f"{url}#shared",)))
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as c:
            r = await c.post("/v1/poses", json=_body(entry, "precomputed"))
    assert r.status_code == 200 and r.json()["source"] == "precomputed"
    assert _found(r.json(), entry.pose)


async def test_service_loads_a_memory_from_a_secured_cluster(memory_file: tuple[Path, Any]) -> None:
    """A password-protected Redis Cluster: built with `memory build`'s saver, loaded by a replica.

    The replica reaches it with the same settings as its store (cluster flag, password).
    """
    from redis.exceptions import RedisClusterException

    from memory_store.object_space import RedisOptions, load_memory, save_to_redis
    from support.redis_cluster import RedisClusterServers

    path, entry = memory_file
    password = "cluster-secret-0123"
    with RedisClusterServers(password=password) as cluster:
        options = RedisOptions(cluster=True, password=password)
        assert save_to_redis(read_memory_file(path), cluster.url, "gripper", options) > 0
        with pytest.raises(RedisClusterException, match="authenticated"):  # no password
            load_memory(f"{cluster.url}#gripper", RedisOptions(cluster=True))
        settings = Settings(
            redis_url=cluster.url,
            redis_cluster=True,
            redis_password=password,  # type: ignore[arg-type]  # coerced to SecretStr
            precomputed_memories=(f"{cluster.url}#gripper",),
        )
        app = create_app(settings, warm_pool=False)
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as c:
                r = await c.post("/v1/poses", json=_body(entry, "precomputed"))
                ready = await c.get("/readyz")
    assert r.status_code == 200 and r.json()["source"] == "precomputed", r.text
    assert _found(r.json(), entry.pose)
    assert ready.status_code == 200


async def test_the_default_mode_is_memory_and_answers_as_exact_over_a_stream() -> None:
    """Issue 13: with no ``mode`` a request uses the memory; over a stream of grasps (each
    sent twice, then in ``mode: exact``) every answer equals the exact one, the repeats from
    memory."""

    def same(a: dict[str, Any], b: dict[str, Any]) -> bool:
        return without_timing(a, "source") == without_timing(b, "source")

    app = create_app(Settings(workers=1))
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
            sources = []
            for case in refsim.random_grasps(np.random.default_rng(31), 10):
                body = {k: v for k, v in case.request.items() if k != "options"}
                first = (await client.post("/v1/poses", json=body)).json()
                again = (await client.post("/v1/poses", json=body)).json()
                exact = (
                    await client.post("/v1/poses", json={**body, "options": {"mode": "exact"}})
                ).json()
                sources.append((first["source"], again["source"], exact["source"]))
                assert same(first, exact) and same(again, exact)
            assert set(sources) == {("solver", "memory", "solver")}
            stats = (await client.get("/v1/memory/stats")).json()
            assert stats["hits"] == 10 and stats["misses"] == 10
