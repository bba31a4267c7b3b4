"""Inline hands and parts are validated once per distinct wire form (issue 13)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from graspose.core.errors import InvalidInputError
from graspose.wire_json import ParsedModels, hand_from_dict, object_from_dict, parse_pose_request
from support.service_fixtures import rest_in_process

ROOT = Path(__file__).resolve().parents[2]
BODY = json.loads((ROOT / "examples/requests/two_finger_two_link__pentagon.json").read_text())


def test_the_same_wire_form_gives_the_same_object() -> None:
    models = ParsedModels()
    hand = models.hand(BODY["hand"])
    again = models.hand(copy.deepcopy(BODY["hand"]))
    assert again is hand and hand == hand_from_dict(BODY["hand"])
    reordered = dict(reversed(list(BODY["objects"][0].items())))  # key order does not matter
    part = models.object(BODY["objects"][0])
    assert models.object(reordered) is part and part == object_from_dict(BODY["objects"][0])
    assert (models.hits, models.misses) == (2, 2)


def test_other_content_is_validated_anew() -> None:
    models = ParsedModels()
    part = models.object(BODY["objects"][0])
    moved = copy.deepcopy(BODY["objects"][0])
    moved["vertices"][0][0] += 1e-9
    other = models.object(moved)
    assert other is not part and other.vertices[0][0] == part.vertices[0][0] + 1e-9
    assert models.misses == 2


def test_a_bad_model_raises_every_time_as_the_parser_does() -> None:
    models = ParsedModels()
    bad = copy.deepcopy(BODY["objects"][0])
    bad["vertices"] = bad["vertices"][::-1]  # clockwise
    with pytest.raises(InvalidInputError) as plain:
        object_from_dict(bad, "objects[0]")
    for _ in range(2):
        with pytest.raises(InvalidInputError) as cached:
            models.object(bad, "objects[0]")
        assert (cached.value.field, cached.value.message) == (
            plain.value.field,
            plain.value.message,
        )
    assert len(models) == 0
    with pytest.raises(InvalidInputError) as info:  # not JSON-shaped: the parser's own error
        models.hand(["not", "an", "object"], "hand")
    assert info.value.field == "hand"


def test_it_holds_at_most_size_models() -> None:
    models = ParsedModels(size=2)
    parts = []
    for k in range(3):
        part = copy.deepcopy(BODY["objects"][0])
        part["id"] = f"part-{k}"
        parts.append(part)
        models.object(part)
    assert len(models) == 2
    first = models.object(parts[0])  # evicted: validated again
    assert models.misses == 4 and first.id == "part-0"


def test_a_request_uses_the_models_it_was_given() -> None:
    models = ParsedModels()
    a = parse_pose_request(BODY, models=models)
    b = parse_pose_request(copy.deepcopy(BODY), models=models)
    assert a.hand is b.hand and a.objects[0] is b.objects[0]
    assert a == b


@pytest.mark.anyio
async def test_the_service_validates_a_repeated_hand_and_part_once() -> None:
    async with rest_in_process() as (app, client):
        service = app.state.service
        # exact: every request is parsed (a repeated memory body is answered from its bytes)
        body = {**BODY, "options": {**BODY.get("options", {}), "mode": "exact"}}
        answers = [(await client.post("/v1/poses", json=body)).json() for _ in range(3)]
        assert (service.models.misses, service.models.hits) == (2, 4)
        assert answers[0]["candidates"] == answers[2]["candidates"]
