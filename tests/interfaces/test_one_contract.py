"""One contract, one parser: a bad request gets the same field and message on every interface.

REST (``POST /v1/poses``), gRPC (``Poses.Solve``, through the Python client's converter) and
the CLI (``graspose solve``) all parse a request with :mod:`graspose.wire_json` and the
domain types (DESIGN.md §5: identical answers across interfaces).  The gallery holds values
each interface can carry; shapes only JSON can express (an unknown key, a string for a
number) are checked on REST and the CLI.  A second test greps the source: the id pattern, the
option bounds and the option names are each written in one place.
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from graspose_client import GrasposeClientError

from graspose.cli import main
from graspose.core.calibration.wrench_sim import simulate_wrenches
from graspose.core.model import OPTION_BOUNDS, OPTION_NAMES, RESOURCE_ID
from support.bad_requests import with_
from support.service_fixtures import HAND, SQUARE, Stack, pose_request, rest_and_grpc

ROOT = Path(__file__).resolve().parents[2]
Body = dict[str, Any]


@dataclass(frozen=True)
class Bad:
    name: str
    field: str
    edit: Callable[[Body], None]
    grpc: bool = True  # expressible in the proto messages


def _set(path: str, value: Any) -> Callable[[Body], None]:
    """An edit putting ``value`` at a dotted path with [i] indices (``hand.fingers[0].flex``)."""

    def edit(body: Body) -> None:
        with_(path, value, body)

    return edit


def _drop(key: str) -> Callable[[Body], None]:
    return lambda body: body.pop(key)


def _edits(*edits: Callable[[Body], None]) -> Callable[[Body], None]:
    def edit(body: Body) -> None:
        for e in edits:
            e(body)

    return edit


GALLERY = [
    Bad("noise-too-large", "options.joint_noise", _set("options.joint_noise", 0.25)),
    Bad("noise-negative", "options.joint_noise", _set("options.joint_noise", -0.1)),
    Bad("no-candidates", "options.max_candidates", _set("options.max_candidates", 0)),
    Bad("deadline-too-long", "options.deadline_ms", _set("options.deadline_ms", 1e6)),
    Bad("nodes-too-many", "options.max_nodes", _set("options.max_nodes", 10**9)),
    Bad("samples-too-many", "options.family_samples", _set("options.family_samples", 101)),
    Bad("mode-unknown", "options.mode", _set("options.mode", "fast")),
    Bad("faces-unknown", "options.faces", _set("options.faces", "outer")),
    Bad("closing-unknown", "options.closing", _set("options.closing", "gripping")),
    Bad("advice-unknown", "options.disambiguation", _set("options.disambiguation", "ask")),
    Bad("flex-two", "hand.fingers[0].flex", _set("hand.fingers[0].flex", 2)),
    Bad(
        "link-negative",
        "hand.fingers[1].links[0].length",
        _set("hand.fingers[1].links[0].length", -0.01),
    ),
    Bad(
        "limits-reversed",
        "hand.fingers[0].joint_limits[1]",
        _set("hand.fingers[0].joint_limits[1]", [1.0, 0.0]),
    ),
    Bad("name-too-long", "hand.fingers[0].name", _set("hand.fingers[0].name", "f" * 65)),
    Bad("palm-zero-width", "hand.palm.width", _set("hand.palm.width", 0.0)),
    Bad("angle-past-limit", "joint_angles[0][0]", _set("joint_angles[0][0]", 3.0)),
    Bad("angles-one-short", "joint_angles[1]", _set("joint_angles[1]", [0.1])),
    Bad("flags-one-short", "torque_flags[0]", _set("torque_flags[0]", [True])),
    Bad(
        "object-clockwise",
        "objects[0].vertices",
        _set("objects[0].vertices", SQUARE["vertices"][::-1]),
    ),
    Bad("object-id-space", "objects[0].id", _set("objects[0].id", "a b")),
    Bad("hand-id-space", "hand_id", _edits(_drop("hand"), _set("hand_id", "no such/hand"))),
    Bad("no-objects", "objects", _drop("objects")),
    Bad(
        "prior-not-definite",
        "options.prior.covariance",
        _set(
            "options.prior",
            {
                "kind": "gaussian",
                "mean": {"x": 0.0, "y": 0.05, "theta": 0.0},
                "covariance": [[1e-4, 0.0, 0.0], [0.0, -1e-4, 0.0], [0.0, 0.0, 0.01]],
            },
        ),
    ),
    Bad(
        "box-empty",
        "options.prior.high.x",
        _set(
            "options.prior",
            {
                "kind": "box",
                "low": {"x": 0.01, "y": 0.0, "theta": -1.0},
                "high": {"x": 0.0, "y": 0.1, "theta": 1.0},
            },
        ),
    ),
    # JSON only: the proto has no unknown keys and typed fields
    Bad("unknown-top-level", "colour", _set("colour", "red"), grpc=False),
    Bad("unknown-option", "options.speed", _set("options.speed", 1), grpc=False),
    Bad(
        "unknown-hand-field",
        "hand.fingers[0].colour",
        _set("hand.fingers[0].colour", 1),
        grpc=False,
    ),
    Bad("noise-a-string", "options.joint_noise", _set("options.joint_noise", "0.1"), grpc=False),
    Bad("flex-a-float", "hand.fingers[0].flex", _set("hand.fingers[0].flex", 1.0), grpc=False),
    Bad("flag-a-number", "torque_flags[0][0]", _set("torque_flags[0][0]", 1), grpc=False),
    Bad("key-not-a-name", '[""]', lambda body: body.update({"": 1}), grpc=False),
    # a null where a required list is due (found by the REST fuzz test: it was a 500)
    Bad("flags-null", "torque_flags", _set("torque_flags", None), grpc=False),
    Bad("angles-null", "joint_angles", _set("joint_angles", None), grpc=False),
]


def _body(bad: Bad) -> Body:
    body = copy.deepcopy(pose_request())
    body["options"] = {"mode": "exact"}
    bad.edit(body)
    return body


@pytest.fixture(scope="module")
def anyio_backend() -> str:
    return "asyncio"


@pytest.fixture(scope="module")
async def stack() -> AsyncIterator[Stack]:
    async with rest_and_grpc() as s:
        yield s


async def _rest(stack: Stack, body: Body) -> tuple[str, str]:
    r = await stack.rest.post("/v1/poses", json=body)
    assert r.status_code == 422, r.text
    problem = r.json()
    assert problem["type"].endswith(":invalid-input"), problem
    return problem["field"], problem["detail"]


async def _grpc(stack: Stack, body: Body) -> tuple[str, str]:
    with pytest.raises(GrasposeClientError) as info:
        await stack.grpc.poses(body)
    assert info.value.code == "INVALID_ARGUMENT", info.value
    assert info.value.field is not None
    return info.value.field, str(info.value)


def _cli(body: Body, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[str, str]:
    path = tmp_path / "request.json"
    path.write_text(json.dumps(body))
    assert main(["solve", str(path)]) == 1
    error = json.loads(capsys.readouterr().out)["error"]
    return error["field"], error["detail"]


@pytest.mark.anyio
@pytest.mark.parametrize("bad", GALLERY, ids=lambda b: b.name)
async def test_a_bad_request_reads_the_same_on_every_interface(
    bad: Bad, stack: Stack, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    body = _body(bad)
    field, detail = await _rest(stack, body)
    assert field == bad.field, detail
    assert _cli(body, tmp_path, capsys) == (field, detail)
    if bad.grpc:
        g_field, g_message = await _grpc(stack, body)
        assert g_field == field
        assert detail in g_message, (detail, g_message)


# ------------------------------------------------------------------ written once

SOURCES = sorted(
    p
    for folder in ("service/graspose", "memory_store", "clients/python/graspose_client")
    for p in (ROOT / folder).rglob("*.py")
    if "/gen/" not in str(p) and "/_gen/" not in str(p)
)


def _occurrences(pattern: str) -> list[str]:
    found = []
    for p in SOURCES:
        for n, line in enumerate(p.read_text().splitlines(), 1):
            if re.search(pattern, line):
                found.append(f"{p.relative_to(ROOT)}:{n}")
    return found


def test_the_id_pattern_is_written_once() -> None:
    found = _occurrences(re.escape(RESOURCE_ID.pattern))
    assert [loc.split(":")[0] for loc in found] == ["service/graspose/core/model.py"], found


@pytest.mark.parametrize("name", sorted(OPTION_BOUNDS))
def test_each_option_bound_is_written_once(name: str) -> None:
    lo, hi, _unit = OPTION_BOUNDS[name]
    assert len(_occurrences(rf'"{name}": \(')) == 1, name  # OPTION_BOUNDS itself
    # nothing restates the pair as keyword limits (the schemas read OPTION_BOUNDS)
    pair = rf"\bge\s*=\s*{re.escape(repr(lo))}\b.*\ble\s*=\s*{re.escape(repr(hi))}\b"
    assert _occurrences(pair) == [], name


def test_the_option_names_are_listed_once_in_the_service() -> None:
    listed = _occurrences(r'^\s*"family_samples",$')
    in_service = [loc for loc in listed if loc.startswith("service/")]
    assert [loc.split(":")[0] for loc in in_service] == ["service/graspose/core/model.py"]
    # The Python client cannot import the service: its one copy is held to OPTION_NAMES by
    # tests/interfaces/test_closing.py.
    assert len(listed) - len(in_service) <= 1, listed
    assert "family_samples" in OPTION_NAMES


# ------------------------------------------------------- every value, everywhere

ODD_VALUES: list[Any] = [None, 0, -1, 1.5, True, "", "x", [], [None], {}, {"a": 1}, 10**30]


def _paths(node: Any, prefix: str = "") -> list[str]:
    """Every dotted path of ``node``'s keys and list items (``hand.fingers[0].links[1]``)."""
    out: list[str] = []
    if isinstance(node, dict):
        for k, v in node.items():
            p = f"{prefix}.{k}" if prefix else k
            out += [p, *_paths(v, p)]
    elif isinstance(node, list):
        for i, v in enumerate(node):
            p = f"{prefix}[{i}]"
            out += [p, *_paths(v, p)]
    return out


def _pose_body() -> Body:
    body = copy.deepcopy(pose_request())
    body["options"] = {"mode": "exact", "max_nodes": 20_000, "deadline_ms": 2000.0}
    return body


def _calibration_body() -> Body:
    request, _ = simulate_wrenches(3, 4, seed=1)
    return copy.deepcopy(request)


BODIES: list[tuple[str, str, Callable[[], Body]]] = [
    ("POST", "/v1/poses", _pose_body),
    (
        "POST",
        "/v1/grasps:simulate",
        lambda: {
            "hand": copy.deepcopy(HAND),
            "object": copy.deepcopy(SQUARE),
            "pose": {"x": 0.0, "y": 0.05, "theta": 0.3},
        },
    ),
    ("PUT", "/v1/hands/sweep-hand", lambda: copy.deepcopy(HAND)),
    ("PUT", "/v1/objects/sweep-object", lambda: {"vertices": copy.deepcopy(SQUARE["vertices"])}),
    ("POST", "/v1/calibrations", _calibration_body),
    (
        "POST",
        "/v1/orientations",
        lambda: {
            "measured_normals": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            "model_normals": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        },
    ),
]


@pytest.mark.anyio
@pytest.mark.parametrize(("method", "url", "make"), BODIES, ids=[b[1] for b in BODIES])
async def test_no_odd_value_anywhere_in_a_body_is_a_500(
    stack: Stack, method: str, url: str, make: Callable[[], Body]
) -> None:
    # The REST fuzz test once found `torque_flags: null` answered with a 500 (an assert in
    # the parser). This sweeps every path of a valid body with every odd value instead.
    good = make()
    assert (await stack.rest.request(method, url, json=good)).status_code == 200
    statuses: dict[int, int] = {}
    for path in _paths(good):
        for value in ODD_VALUES:
            body = copy.deepcopy(good)
            with_(path, value, body)
            r = await stack.rest.request(method, url, json=body)
            statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
            assert r.status_code in (200, 422), (path, value, r.text[:300])
            if r.status_code == 422:
                assert r.json()["field"], (path, value, r.text[:300])
    assert statuses.get(422, 0) > 30, statuses
    # and keys no body knows, at the top level: each named (an empty key once named none)
    for key in ("", "a b", "colour"):
        r = await stack.rest.request(method, url, json={**good, key: 1})
        assert r.status_code == 422 and r.json()["field"], (key, r.text[:300])
