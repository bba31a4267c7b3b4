"""The closing strategy through every interface: REST, gRPC, the CLI, the registry, the memory."""

from __future__ import annotations

import copy
import json
from collections.abc import AsyncIterator
from typing import Any

import pytest
from graspose_client.errors import GrasposeClientError

from graspose.cli import main as cli_main
from graspose.cli import solve_request
from support.service_fixtures import HAND, POSES, SQUARE, Stack, pose_request, rest_and_grpc

pytestmark = pytest.mark.anyio
PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
async def stack() -> AsyncIterator[Stack]:
    async with rest_and_grpc() as both:
        yield both


def body_with(closing_option: str | None = None, hand_closing: str | None = None) -> Any:
    body = pose_request(SQUARE, POSES[1])
    if hand_closing is not None:
        body["hand"] = {**body["hand"], "closing": hand_closing}
    if closing_option is not None:
        body["options"] = {**(body.get("options") or {}), "closing": closing_option}
    return body


def poses(answer: dict[str, Any]) -> list[tuple[float, float, float]]:
    return sorted(
        (c["pose"]["x"], c["pose"]["y"], c["pose"]["theta"]) for c in answer["candidates"]
    )


async def test_an_unknown_closing_names_the_field(stack: Stack) -> None:
    for body, field in (
        (body_with(closing_option="squeeze"), "options.closing"),
        (body_with(hand_closing="squeeze"), "hand.closing"),
    ):
        r = await stack.rest.post("/v1/poses", json=body)
        assert r.status_code == 422 and r.headers["content-type"].startswith(PROBLEM), r.text
        assert r.json()["field"] == field
        with pytest.raises(GrasposeClientError) as err:
            await stack.grpc.poses(body)
        assert err.value.code == "INVALID_ARGUMENT"
        assert field in str(err.value)
    r = await stack.rest.put("/v1/hands/bad-closing", json={**HAND, "closing": "squeeze"})
    assert r.status_code == 422 and r.json()["field"] == "closing", r.text


def test_the_cli_names_the_field(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "req.json"
    path.write_text(json.dumps(body_with(closing_option="squeeze")))
    assert cli_main(["solve", str(path)]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["error"]["field"] == "options.closing"


async def test_the_request_overrides_the_registered_hand(stack: Stack) -> None:
    r = await stack.rest.put("/v1/hands/squeezer", json={**HAND, "closing": "simultaneous"})
    assert r.status_code in (200, 201), r.text
    assert (await stack.rest.get("/v1/hands/squeezer")).json()["closing"] == "simultaneous"
    by_id = body_with()
    del by_id["hand"]
    by_id["hand_id"] = "squeezer"
    as_registered = (await stack.rest.post("/v1/poses", json=by_id)).json()
    assert poses(as_registered) == poses(solve_request(body_with(hand_closing="simultaneous")))
    overridden = copy.deepcopy(by_id)
    overridden["options"] = {"closing": "sequential"}
    answer = (await stack.rest.post("/v1/poses", json=overridden)).json()
    assert poses(answer) == poses(solve_request(body_with(closing_option="sequential")))
    via_grpc = await stack.grpc.poses(overridden)
    assert poses(via_grpc) == poses(answer)


async def test_the_memory_never_serves_the_other_strategy(stack: Stack) -> None:
    sequential = body_with_closing(pose_request(SQUARE, POSES[2]), "sequential")
    assert sequential["options"]["mode"] == "memory"
    simultaneous = body_with_closing(sequential, "simultaneous")
    first = (await stack.rest.post("/v1/poses", json=sequential)).json()
    again = (await stack.rest.post("/v1/poses", json=sequential)).json()
    assert (first["source"], again["source"]) == ("solver", "memory")
    other = (await stack.rest.post("/v1/poses", json=simultaneous)).json()
    assert other["source"] == "solver", "an entry made under sequential closing was served"
    assert poses(other) == poses(solve_request(simultaneous))
    # the same strategy taken from the hand answers alike (from its own key)
    by_hand = copy.deepcopy(sequential)
    by_hand["hand"]["closing"] = "simultaneous"
    del by_hand["options"]["closing"]
    for source in ("solver", "memory"):
        answer = (await stack.rest.post("/v1/poses", json=by_hand)).json()
        assert answer["source"] == source and poses(answer) == poses(other)


def test_simultaneous_keeps_what_sequential_verifies() -> None:
    """Closing simultaneously drops the path tests, so no sequential candidate is lost."""
    for obj, pose in ((SQUARE, POSES[0]), (SQUARE, POSES[1]), (SQUARE, POSES[3])):
        body = pose_request(obj, pose)
        seq = poses(solve_request(body_with_closing(body, "sequential")))
        sim = poses(solve_request(body_with_closing(body, "simultaneous")))
        assert seq and all(
            any(abs(a - b) < 1e-9 for b in (s[2] for s in sim)) for a in (p[2] for p in seq)
        )
        assert len(sim) >= len(seq)


def body_with_closing(body: dict[str, Any], closing: str) -> dict[str, Any]:
    out = copy.deepcopy(body)
    out["options"] = {**(out.get("options") or {}), "closing": closing}
    return out


def test_every_interface_knows_the_same_options() -> None:
    """The option names are defined once (core/model.py); the wire formats carry them all."""
    from graspose_client import convert as client_convert

    from graspose.core.model import OPTION_NAMES
    from graspose.grpc.gen import poses_pb2 as ppb
    from graspose.rest.schemas import OptionsSchema

    assert set(ppb.Options.DESCRIPTOR.fields_by_name) == set(OPTION_NAMES)
    assert set(OptionsSchema.model_fields) == set(OPTION_NAMES)
    assert set(client_convert._OPTIONS) == set(OPTION_NAMES)
