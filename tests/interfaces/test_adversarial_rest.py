"""Adversarial REST inputs: every bad body gets a 4xx problem naming the field, or a bounded 200.

One app for the module (a real solver pool, the embedded store), reached in process through
httpx's ASGI transport; the oversized and streamed bodies also go over real HTTP to a uvicorn
server.  Each gallery case states the status, the problem type and the ``field`` it must name.
"""

from __future__ import annotations

import asyncio
import copy
import dataclasses
import json
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Any

import httpx
import pytest
import uvicorn

from graspose.app.settings import Settings
from graspose.core.calibration.wrench_sim import simulate_wrenches
from graspose.rest import create_app
from support.bad_requests import base, big_hand, explosion, polygon, with_, without
from support.ports import free_port
from support.service_fixtures import HAND, SQUARE

pytestmark = pytest.mark.anyio
PROBLEM = "application/problem+json"
MAX_BODY = 1 << 20
#: A bounded answer takes at most its deadline plus this much (2 shared cores, a spawn pool).
SLACK_S = 5.0

Body = dict[str, Any]


@pytest.fixture(scope="module")
async def client() -> AsyncIterator[httpx.AsyncClient]:
    # A generous stuck-worker margin: these tests time the solver's own deadline (below), not
    # the pool's 504 policy, which a loaded CI machine could otherwise trip.
    settings = Settings(max_body_bytes=MAX_BODY, workers=1, deadline_margin_ms=4000.0)
    app = create_app(settings)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(
            transport=transport, base_url="http://graspose", timeout=60.0
        ) as c:
            yield c


def assert_problem(r: httpx.Response, status: int, field: str | None, slug: str | None) -> Body:
    assert r.status_code == status, (r.status_code, r.text[:500])
    assert r.headers["content-type"].startswith(PROBLEM), r.headers
    p: Body = r.json()
    assert p["status"] == status and p["title"] and p["detail"], p
    if slug is not None:
        assert p["type"] == f"urn:graspose:problem:{slug}", p
    if field is not None:
        assert p.get("field") == field, p
        if slug == "validation-error":
            assert p["errors"] and p["errors"][0]["field"] == field, p
    return p


def nested(depth: int) -> Any:
    value: Any = 0.1
    for _ in range(depth):
        value = [value]
    return value


def calibration(n_samples: int = 8) -> Body:
    request, _ = simulate_wrenches(3, n_samples, seed=3)
    return copy.deepcopy(request)


def calibration_with(path: str, value: Any) -> Body:
    return with_(path, value, calibration())


# ----------------------------------------------------------------------- gallery


@dataclasses.dataclass(frozen=True)
class Bad:
    """One adversarial request and what it must answer."""

    name: str
    status: int
    field: str | None
    slug: str | None
    body: Callable[[], Any] = dataclasses.field(repr=False, default=base)
    raw: Callable[[], bytes] | None = dataclasses.field(repr=False, default=None)
    path: str = "/v1/poses"
    method: str = "POST"
    ctype: str = "application/json"


def _raw_literal(literal: str) -> Callable[[], bytes]:
    def make() -> bytes:
        text = json.dumps(base())
        # the first joint angle becomes the literal
        first = json.dumps(base()["joint_angles"][0][0])
        return text.replace(first, literal, 1).encode()

    return make


def _long(n: int) -> str:
    return "x" * n


PATH = "validation-error"  # path parameters: FastAPI checks them against the id pattern
II = "invalid-input"
POSES: list[Bad] = [
    # ---- non-finite numbers: JSON literals (400), overflowing exponents (422, they parse as inf)
    Bad("nan-literal", 400, "body", "invalid-json", raw=_raw_literal("NaN")),
    Bad("infinity-literal", 400, "body", "invalid-json", raw=_raw_literal("Infinity")),
    Bad("minus-infinity-literal", 400, "body", "invalid-json", raw=_raw_literal("-Infinity")),
    Bad("exponent-1e400-angle", 422, "joint_angles[0][0]", II, raw=_raw_literal("1e400")),
    Bad("exponent-minus-1e400-angle", 422, "joint_angles[0][0]", II, raw=_raw_literal("-1e400")),
    Bad(
        "exponent-palm-width",
        422,
        "hand.palm.width",
        II,
        raw=lambda: json.dumps(with_("hand.palm.width", 123.0)).replace("123.0", "1e999").encode(),
    ),
    Bad(
        "exponent-deadline",
        422,
        "options.deadline_ms",
        II,
        raw=lambda: (
            json.dumps(with_("options.deadline_ms", 77.0)).replace("77.0", "1e400").encode()
        ),
    ),
    # ---- mismatched list lengths
    Bad(
        "angles-one-finger-short",
        422,
        "joint_angles",
        II,
        lambda: with_("joint_angles", base()["joint_angles"][:1]),
    ),
    Bad(
        "angles-extra-finger",
        422,
        "joint_angles",
        II,
        lambda: with_("joint_angles", base()["joint_angles"] * 2),
    ),
    Bad("angles-joint-short", 422, "joint_angles[1]", II, lambda: with_("joint_angles[1]", [0.1])),
    Bad("angles-empty", 422, "joint_angles", II, lambda: with_("joint_angles", [])),
    Bad(
        "flags-finger-short", 422, "torque_flags", II, lambda: with_("torque_flags", [[True, True]])
    ),
    Bad(
        "flags-joint-long",
        422,
        "torque_flags[0]",
        II,
        lambda: with_("torque_flags[0]", [True, True, True]),
    ),
    Bad(
        "link-contacts-short",
        422,
        "link_contacts[1]",
        II,
        lambda: with_("link_contacts", [[True, None], [False]]),
    ),
    Bad(
        "limits-fewer-than-links",
        422,
        "hand.fingers[0].joint_limits",
        II,
        lambda: with_("hand.fingers[0].joint_limits", [[-0.5, 1.6]]),
    ),
    Bad(
        "links-more-than-angles",
        422,
        "joint_angles[0]",
        II,
        lambda: with_(
            "hand.fingers[0].joint_limits",
            [[-0.5, 1.6]] * 3,
            with_("hand.fingers[0].links", [{"length": 0.03, "width": 0.01}] * 3),
        ),
    ),
    # ---- polygons
    Bad(
        "polygon-over-the-vertex-limit",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", polygon(65)),
    ),
    Bad(
        "polygon-10k-vertices",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", polygon(10_000)),
    ),
    Bad(
        "polygon-self-intersecting",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", [[0, 0], [0.02, 0.02], [0.02, 0], [0, 0.02]]),
    ),
    Bad(
        "polygon-zero-area",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", [[0, 0], [0.01, 0], [0.02, 0]]),
    ),
    Bad(
        "polygon-duplicate-vertex",
        422,
        "objects[0].vertices[1]",
        II,
        lambda: with_("objects[0].vertices", [[0, 0], [0.02, 0], [0.02, 0], [0.02, 0.02]]),
    ),
    Bad(
        "polygon-clockwise",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", polygon(5, ccw=False)),
    ),
    Bad(
        "polygon-two-vertices",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", [[0, 0], [0.02, 0]]),
    ),
    Bad(
        "polygon-3d-vertex",
        422,
        "objects[0].vertices[2]",
        II,
        lambda: with_("objects[0].vertices[2]", [0.02, 0.02, 0.0]),
    ),
    Bad(
        "polygon-huge-coordinates-self-intersecting",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", [[0, 0], [1e300, 1e300], [1e300, 0], [0, 1e300]]),
    ),
    Bad(
        "polygon-huge-coordinates-clockwise",
        422,
        "objects[0].vertices",
        II,
        lambda: with_("objects[0].vertices", [[0, 0], [0, 1e300], [1e300, 1e300], [1e300, 0]]),
    ),
    Bad(
        "too-many-objects",
        422,
        "objects",
        II,
        lambda: with_("objects", [{"id": f"o{i}", "vertices": polygon(4)} for i in range(17)]),
    ),
    Bad("duplicate-object-ids", 422, "objects", II, lambda: with_("objects", [SQUARE, SQUARE])),
    Bad("no-object", 422, "objects", II, lambda: with_("objects", [])),
    # ---- degenerate hands
    Bad(
        "zero-length-link",
        422,
        "hand.fingers[0].links[0].length",
        II,
        lambda: with_("hand.fingers[0].links[0].length", 0.0),
    ),
    Bad(
        "negative-length-link",
        422,
        "hand.fingers[1].links[1].length",
        II,
        lambda: with_("hand.fingers[1].links[1].length", -0.01),
    ),
    Bad(
        "zero-width-link",
        422,
        "hand.fingers[0].links[1].width",
        II,
        lambda: with_("hand.fingers[0].links[1].width", 0.0),
    ),
    Bad("zero-width-palm", 422, "hand.palm.width", II, lambda: with_("hand.palm.width", 0.0)),
    Bad(
        "sub-micrometre-link",
        422,
        "hand.fingers[0].links[0].length",
        II,
        lambda: with_("hand.fingers[0].links[0].length", 1e-300),
    ),
    Bad(
        "sub-micrometre-link-width",
        422,
        "hand.fingers[1].links[1].width",
        II,
        lambda: with_("hand.fingers[1].links[1].width", 1e-12),
    ),
    Bad(
        "sub-micrometre-palm-width",
        422,
        "hand.palm.width",
        II,
        lambda: with_("hand.palm.width", 1e-9),
    ),
    Bad(
        "sub-micrometre-palm-face",
        422,
        "hand.palm.end",
        II,
        lambda: with_("hand.palm.end", [HAND["palm"]["start"][0] + 1e-8, 0.0]),
    ),
    Bad(
        "zero-length-palm",
        422,
        "hand.palm.end",
        II,
        lambda: with_("hand.palm.end", HAND["palm"]["start"]),
    ),
    Bad(
        "inverted-joint-limits",
        422,
        "hand.fingers[1].joint_limits[0]",
        II,
        lambda: with_("hand.fingers[1].joint_limits[0]", [1.6, -0.5]),
    ),
    Bad(
        "joint-range-over-a-turn",
        422,
        "hand.fingers[0].joint_limits[1]",
        II,
        lambda: with_("hand.fingers[0].joint_limits[1]", [-4.0, 4.0]),
    ),
    Bad("flex-zero", 422, "hand.fingers[0].flex", II, lambda: with_("hand.fingers[0].flex", 0)),
    Bad("flex-string", 422, "hand.fingers[0].flex", II, lambda: with_("hand.fingers[0].flex", "1")),
    Bad("no-fingers", 422, "hand.fingers", II, lambda: with_("hand.fingers", [])),
    Bad("nine-fingers", 422, "hand.fingers", II, lambda: with_("hand", big_hand(9, 1))),
    Bad("nine-links", 422, "hand.fingers[0].links", II, lambda: with_("hand", big_hand(1, 9))),
    Bad(
        "angle-outside-limits",
        422,
        "joint_angles[0][1]",
        II,
        lambda: with_("joint_angles[0][1]", 3.0),
    ),
    # ---- deep nesting, long strings
    Bad(
        "deeply-nested-angles",
        422,
        "joint_angles[0][0]",
        II,
        lambda: with_("joint_angles[0][0]", nested(200)),
    ),
    Bad("deeply-nested-unknown-field", 422, "deep", II, lambda: with_("deep", nested(500))),
    Bad(
        "nesting-beyond-the-parser",
        400,
        "body",
        "invalid-json",
        raw=lambda: b'{"joint_angles": ' + b"[" * 200_000 + b"]" * 200_000 + b"}",
    ),
    Bad("long-hand-id", 422, "hand_id", II, lambda: {**without("hand"), "hand_id": _long(100_000)}),
    Bad(
        "long-finger-name",
        422,
        "hand.fingers[0].name",
        II,
        lambda: with_("hand.fingers[0].name", _long(65)),
    ),
    Bad("long-object-id", 422, "objects[0].id", II, lambda: with_("objects[0].id", _long(129))),
    Bad(
        "object-id-with-control-chars",
        422,
        "objects[0].id",
        II,
        lambda: with_("objects[0].id", "sq\u0000are\n"),
    ),
    Bad("unicode-object-id", 422, "objects[0].id", II, lambda: with_("objects[0].id", "квадрат")),
    Bad("long-mode", 422, "options.mode", II, lambda: with_("options.mode", _long(50_000))),
    # ---- content types and bodies that are not JSON objects
    Bad("text-plain", 415, "content-type", "unsupported-media-type", ctype="text/plain"),
    Bad(
        "form-encoded",
        415,
        "content-type",
        "unsupported-media-type",
        ctype="application/x-www-form-urlencoded",
    ),
    Bad("no-content-type", 415, "content-type", "unsupported-media-type", ctype=""),
    Bad(
        "xml",
        415,
        "content-type",
        "unsupported-media-type",
        ctype="application/xml",
        raw=lambda: b"<poses/>",
    ),
    Bad("invalid-utf8", 400, "body", "invalid-json", raw=lambda: b'{"hand": "\xff\xfe"}'),
    Bad(
        "truncated-json", 400, "body", "invalid-json", raw=lambda: json.dumps(base()).encode()[:-7]
    ),
    Bad("empty-body", 422, "body", II, raw=lambda: b""),
    Bad("body-is-a-list", 422, "body", II, lambda: [base()]),
    Bad("body-is-a-string", 422, "body", II, lambda: "hand"),
    Bad("body-is-null", 422, "body", II, lambda: None),
    # ---- unknown fields, wrong types
    Bad("unknown-top-level-field", 422, "colour", II, lambda: with_("colour", "red")),
    Bad("unknown-palm-field", 422, "hand.palm.depth", II, lambda: with_("hand.palm.depth", 0.1)),
    Bad("unknown-option", 422, "options.speed", II, lambda: with_("options.speed", 1)),
    Bad("angles-not-a-list", 422, "joint_angles", II, lambda: with_("joint_angles", "0.1,0.2")),
    Bad(
        "angle-is-a-string",
        422,
        "joint_angles[0][0]",
        II,
        lambda: with_("joint_angles[0][0]", "0.1"),
    ),
    Bad(
        "angle-is-a-bool", 422, "joint_angles[1][0]", II, lambda: with_("joint_angles[1][0]", True)
    ),
    Bad("angle-is-null", 422, "joint_angles[0][1]", II, lambda: with_("joint_angles[0][1]", None)),
    Bad("flag-is-an-int", 422, "torque_flags[0][0]", II, lambda: with_("torque_flags[0][0]", 1)),
    Bad(
        "flag-is-a-string",
        422,
        "torque_flags[1][1]",
        II,
        lambda: with_("torque_flags[1][1]", "true"),
    ),
    Bad("palm-contact-string", 422, "palm_contact", II, lambda: with_("palm_contact", "yes")),
    Bad("objects-not-a-list", 422, "objects", II, lambda: with_("objects", "square")),
    Bad(
        "vertex-is-an-object",
        422,
        "objects[0].vertices[0]",
        II,
        lambda: with_("objects[0].vertices[0]", {"x": 0, "y": 0}),
    ),
    Bad(
        "max-candidates-float",
        422,
        "options.max_candidates",
        II,
        lambda: with_("options.max_candidates", 1.5),
    ),
    Bad(
        "max-candidates-zero",
        422,
        "options.max_candidates",
        II,
        lambda: with_("options.max_candidates", 0),
    ),
    Bad("max-nodes-huge", 422, "options.max_nodes", II, lambda: with_("options.max_nodes", 10**30)),
    Bad("deadline-zero", 422, "options.deadline_ms", II, lambda: with_("options.deadline_ms", 0)),
    Bad(
        "deadline-string",
        422,
        "options.deadline_ms",
        II,
        lambda: with_("options.deadline_ms", "100"),
    ),
    Bad(
        "noise-negative",
        422,
        "options.joint_noise",
        II,
        lambda: with_("options.joint_noise", -1e-3),
    ),
    Bad("mode-unknown", 422, "options.mode", II, lambda: with_("options.mode", "fast")),
    Bad("faces-unknown", 422, "options.faces", II, lambda: with_("options.faces", "outer")),
    Bad("options-a-list", 422, "options", II, lambda: with_("options", ["exact"])),
    Bad("hand-a-number", 422, "hand", II, lambda: with_("hand", 7)),
    Bad("no-hand", 422, "hand", II, lambda: without("hand")),
    Bad("hand-and-hand-id", 422, "hand_id", II, lambda: with_("hand_id", "h1")),
    Bad(
        "unknown-hand-id",
        404,
        "hand_id",
        "unknown-resource",
        lambda: {**without("hand"), "hand_id": "nobody"},
    ),
    Bad(
        "unknown-object-id",
        404,
        "object_ids[1]",
        "unknown-resource",
        lambda: {**without("objects"), "object_ids": ["adv-square", "nothing"]},
    ),
    Bad("no-angles", 422, "joint_angles", II, lambda: without("joint_angles")),
]
RENDER = [
    Bad(
        "render-nan-literal",
        400,
        "body",
        "invalid-json",
        path="/v1/poses:render",
        raw=_raw_literal("NaN"),
    ),
    Bad(
        "render-bad-polygon",
        422,
        "objects[0].vertices",
        II,
        path="/v1/poses:render",
        body=lambda: with_("objects[0].vertices", polygon(5, ccw=False)),
    ),
]
SIMULATE = [
    Bad(
        "simulate-no-pose",
        422,
        "pose",
        II,
        path="/v1/grasps:simulate",
        body=lambda: {"hand": HAND, "object": SQUARE},
    ),
    Bad(
        "simulate-pose-exponent",
        422,
        "pose.theta",
        II,
        path="/v1/grasps:simulate",
        raw=lambda: (
            b'{"hand": %s, "object": %s, "pose": {"x": 0, "y": 0.05, "theta": 1e400}}'
            % (json.dumps(HAND).encode(), json.dumps(SQUARE).encode())
        ),
    ),
    Bad(
        "simulate-overlap",
        422,
        "pose",
        "grasp-simulation",
        path="/v1/grasps:simulate",
        body=lambda: {"hand": HAND, "object": SQUARE, "pose": {"x": 0, "y": 0, "theta": 0}},
    ),
    Bad(
        "simulate-unknown-object-id",
        404,
        "object_id",
        "unknown-resource",
        path="/v1/grasps:simulate",
        body=lambda: {
            "hand": HAND,
            "object_id": "nothing",
            "pose": {"x": 0, "y": 0.05, "theta": 0},
        },
    ),
]
CALIBRATIONS = [
    Bad(
        "calibration-over-the-sample-limit",
        422,
        "samples",
        II,
        path="/v1/calibrations",
        body=lambda: {"samples": [{"forces": [[0.0, 0.0, 1.0]]}] * 20_001},
    ),
    Bad(
        "calibration-no-samples",
        422,
        "samples",
        II,
        path="/v1/calibrations",
        body=lambda: {"samples": []},
    ),
    Bad(
        "calibration-force-exponent",
        422,
        "samples[0].forces",
        II,
        path="/v1/calibrations",
        raw=lambda: (
            json.dumps(calibration_with("samples[0].forces[0][0]", 42.5))
            .replace("42.5", "1e400")
            .encode()
        ),
    ),
    Bad(
        "calibration-force-nan",
        400,
        "body",
        "invalid-json",
        path="/v1/calibrations",
        raw=lambda: (
            json.dumps(calibration_with("samples[0].forces[0][0]", 42.5))
            .replace("42.5", "NaN")
            .encode()
        ),
    ),
    Bad(
        "calibration-two-component-force",
        422,
        "samples[1].forces",
        II,
        path="/v1/calibrations",
        body=lambda: calibration_with("samples[1].forces[0]", [1.0, 2.0]),
    ),
    Bad(
        "calibration-tip-count-changes",
        422,
        "samples[2].forces",
        II,
        path="/v1/calibrations",
        body=lambda: calibration_with("samples[2].forces", [[0.0, 0.0, 1.0]]),
    ),
    Bad(
        "calibration-all-zero",
        422,
        "samples",
        II,
        path="/v1/calibrations",
        body=lambda: {"samples": [{"forces": [[0.0, 0.0, 0.0]] * 3}] * 5},
    ),
    Bad(
        "calibration-huge-forces",
        422,
        "samples[0].forces",
        II,
        path="/v1/calibrations",
        body=lambda: {"samples": [{"forces": [[1e300, -1e300, 1e300]] * 3}] * 5},
    ),
    Bad(
        "calibration-unknown-method",
        422,
        "method",
        II,
        path="/v1/calibrations",
        body=lambda: {**calibration(), "method": "newton"},
    ),
    Bad(
        "calibration-negative-weight",
        422,
        "weight",
        II,
        path="/v1/calibrations",
        body=lambda: {**calibration(), "weight": -1.0},
    ),
    Bad(
        "calibration-tip-masses-mismatch",
        422,
        "tip_masses",
        II,
        path="/v1/calibrations",
        body=lambda: {**calibration(), "tip_masses": [0.1]},
    ),
    Bad(
        "calibration-max-iterations",
        422,
        "max_iterations",
        II,
        path="/v1/calibrations",
        body=lambda: {**calibration(), "max_iterations": 10**9},
    ),
    Bad(
        "calibration-raw-without-rotations",
        422,
        "samples[0].tip_rotations",
        II,
        path="/v1/calibrations",
        body=lambda: {"samples": [{"raw_forces": [[0.0, 0.0, 1.0]] * 3}] * 5},
    ),
    Bad(
        "calibration-not-a-rotation",
        422,
        "samples[0].tip_rotations[0]",
        II,
        path="/v1/calibrations",
        body=lambda: {
            "samples": [
                {
                    "raw_forces": [[0.0, 0.0, 1.0]],
                    "tip_rotations": [[[2, 0, 0], [0, 1, 0], [0, 0, 1]]],
                }
            ]
            * 5
        },
    ),
    Bad(
        "calibration-deep-sample",
        422,
        "samples[0].forces",
        II,
        path="/v1/calibrations",
        body=lambda: calibration_with("samples[0].forces[0][0]", nested(300)),
    ),
]
ORIENTATIONS = [
    Bad(
        "orientation-two-normals",
        422,
        "measured_normals",
        II,
        path="/v1/orientations",
        body=lambda: {
            "measured_normals": [[1, 0, 0], [0, 1, 0]],
            "model_normals": [[1, 0, 0], [0, 1, 0]],
        },
    ),
    Bad(
        "orientation-count-mismatch",
        422,
        "measured_normals",
        II,
        path="/v1/orientations",
        body=lambda: {
            "measured_normals": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "model_normals": [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]],
        },
    ),
    Bad(
        "orientation-zero-normal",
        422,
        "measured_normals[1]",
        II,
        path="/v1/orientations",
        body=lambda: {
            "measured_normals": [[1, 0, 0], [0, 0, 0], [0, 0, 1]],
            "model_normals": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        },
    ),
    Bad(
        "orientation-huge-normals",
        422,
        "measured_normals",
        II,
        path="/v1/orientations",
        body=lambda: {
            "measured_normals": [[1e300, 0, 0], [0, 1e300, 0], [0, 0, 1e300]],
            "model_normals": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        },
    ),
    Bad(
        "orientation-collinear",
        200,
        None,
        None,
        path="/v1/orientations",
        body=lambda: {
            "measured_normals": [[1, 0, 0], [1, 0, 0], [1, 0, 0]],
            "model_normals": [[1, 0, 0], [1, 0, 0], [1, 0, 0]],
        },
    ),
]
REGISTRY = [
    Bad(
        "registry-bad-id",
        422,
        "hand_id",
        PATH,
        path="/v1/hands/has%20space",
        method="PUT",
        body=lambda: HAND,
    ),
    Bad(
        "registry-long-id",
        422,
        "hand_id",
        PATH,
        path="/v1/hands/" + _long(129),
        method="PUT",
        body=lambda: HAND,
    ),
    Bad(
        "registry-degenerate-hand",
        422,
        "fingers[0].links[0].length",
        II,
        path="/v1/hands/adv-bad",
        method="PUT",
        body=lambda: with_("fingers[0].links[0].length", 0.0, copy.deepcopy(HAND)),
    ),
    Bad(
        "registry-hand-unknown-field",
        422,
        "palm.colour",
        II,
        path="/v1/hands/adv-bad",
        method="PUT",
        body=lambda: with_("palm.colour", "red", copy.deepcopy(HAND)),
    ),
    Bad(
        "registry-object-id-mismatch",
        422,
        "id",
        II,
        path="/v1/objects/adv-a",
        method="PUT",
        body=lambda: {"id": "adv-b", "vertices": SQUARE["vertices"]},
    ),
    Bad("registry-get-unknown", 404, None, None, path="/v1/hands/nobody-here", method="GET"),
    Bad(
        "memory-clear-long",
        422,
        "hand",
        PATH,
        path="/v1/memory/hands/" + _long(200),
        method="DELETE",
    ),
    Bad("wrong-method", 405, None, "method-not-allowed", path="/v1/poses", method="GET"),
    Bad("unknown-route", 404, None, "not-found", path="/v1/nothing", method="POST"),
]
GALLERY = POSES + RENDER + SIMULATE + CALIBRATIONS + ORIENTATIONS + REGISTRY


async def send(client: httpx.AsyncClient, case: Bad) -> httpx.Response:
    if case.raw is not None:
        content = case.raw()
    elif case.method in ("GET", "DELETE"):
        content = b""
    else:
        content = json.dumps(case.body()).encode()
    headers = {"content-type": case.ctype} if case.ctype else {}
    return await client.request(case.method, case.path, content=content, headers=headers)


@pytest.fixture(scope="module")
async def registered(client: httpx.AsyncClient) -> None:
    r = await client.put("/v1/objects/adv-square", json={"vertices": SQUARE["vertices"]})
    assert r.status_code == 200, r.text


@pytest.mark.parametrize("case", GALLERY, ids=[c.name for c in GALLERY])
async def test_gallery(client: httpx.AsyncClient, registered: None, case: Bad) -> None:
    t0 = time.perf_counter()
    r = await send(client, case)
    elapsed = time.perf_counter() - t0
    assert elapsed < SLACK_S, f"{case.name} took {elapsed:.1f} s"
    if case.status == 200:  # bounded: an answer, or a problem naming the field
        assert r.status_code in (200, 422), r.text[:500]
        if r.status_code == 422:
            assert assert_problem(r, 422, None, None).get("field"), r.text
        json.loads(r.content)  # strict JSON (no NaN literal)
    else:
        assert_problem(r, case.status, case.field, case.slug)


# ------------------------------------------------------------------ bounded answers


async def test_hand_oddities_get_a_bounded_answer(client: httpx.AsyncClient) -> None:
    """Legal but strange hands: an answer (or a named 422), never a 5xx, in bounded time."""
    same_base = with_("hand.fingers[1].base", HAND["fingers"][0]["base"])
    tiny = with_("hand.fingers[0].links[0].length", 1e-6)
    zero_range = with_("hand.fingers[0].joint_limits[1]", [0.5, 0.5])
    zero_range["joint_angles"][0][1] = 0.5
    far_object = with_("objects[0].vertices", [[v[0] + 1e6, v[1]] for v in SQUARE["vertices"]])
    huge = with_("objects[0].vertices", [[1e300 * v[0], 1e300 * v[1]] for v in polygon(4)])
    huge_hand = with_("hand.palm.end", [1e300, 0.0])
    no_flags = with_("torque_flags", [[None, None], [None, None]])
    for body in (same_base, tiny, zero_range, far_object, huge, huge_hand, no_flags):
        body["options"]["deadline_ms"] = 300.0
        t0 = time.perf_counter()
        r = await client.post("/v1/poses", json=body)
        assert time.perf_counter() - t0 < 0.3 + SLACK_S
        assert r.status_code in (200, 422), r.text[:500]
        if r.status_code == 422:
            assert_problem(r, 422, None, None)["field"]
        else:
            json.loads(r.content)


async def post_timed(
    client: httpx.AsyncClient, path: str, body: Body
) -> tuple[httpx.Response, float]:
    assert len(json.dumps(body)) < MAX_BODY
    t0 = time.perf_counter()
    r = await client.post(path, json=body)
    return r, time.perf_counter() - t0


@pytest.mark.parametrize(
    ("options", "budget_s"),
    [({"deadline_ms": 50.0}, 0.05), ({"max_nodes": 20, "deadline_ms": 60_000.0}, 0.0)],
    ids=["deadline", "node-budget"],
)
async def test_search_explosion_is_cut(
    client: httpx.AsyncClient, options: Body, budget_s: float
) -> None:
    """16 objects x 8 vertices x 4 fingers x 3 links: cut by the budget, ``complete: false``.

    (Small enough that building the hypotheses fits the pool's deadline margin: larger
    searches are ``test_preparation_honours_the_deadline`` below.)
    """
    options = {**options, "faces": "inner"}
    r, elapsed = await post_timed(client, "/v1/poses", explosion(16, 8, 4, 3, options))
    assert r.status_code == 200, r.text[:500]
    assert r.json()["complete"] is False, r.json()["stats"]
    assert elapsed < budget_s + SLACK_S, f"{elapsed:.2f} s for a {budget_s} s budget"
    r, elapsed = await post_timed(client, "/v1/poses:render", explosion(16, 8, 4, 3, options))
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
    assert elapsed < budget_s + SLACK_S


async def test_tree_size_overflow_is_not_a_server_error(client: httpx.AsyncClient) -> None:
    body = explosion(1, 64, 8, 8, {"max_nodes": 20, "faces": "inner"})
    r, elapsed = await post_timed(client, "/v1/poses", body)
    assert r.status_code == 200, r.text[:500]
    assert r.json()["complete"] is False and elapsed < SLACK_S


async def test_preparation_honours_the_deadline(client: httpx.AsyncClient) -> None:
    body = explosion(16, 64, 6, 4, {"deadline_ms": 50.0, "faces": "all"})
    r, elapsed = await post_timed(client, "/v1/poses", body)
    assert r.status_code == 200, r.text[:500]
    assert r.json()["complete"] is False and elapsed < 0.05 + SLACK_S


async def test_registry_domain_errors_name_the_body_field(client: httpx.AsyncClient) -> None:
    bowtie = {"vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]}
    r = await client.put("/v1/objects/adv-bowtie", json=bowtie)
    assert_problem(r, 422, "vertices", II)
    hand = with_("fingers[0].joint_limits[0]", [1.6, -0.5], copy.deepcopy(HAND))
    r = await client.put("/v1/hands/adv-inverted", json=hand)
    assert_problem(r, 422, "fingers[0].joint_limits[0]", II)


async def test_calibration_at_the_sample_limit_is_bounded(client: httpx.AsyncClient) -> None:
    """20 000 samples (the limit): one bounded answer (the body stays under 1 MiB here)."""
    body = {"samples": [{"forces": [[0.0, 0.0, 1.0]]}] * 20_000, "max_iterations": 5}
    t0 = time.perf_counter()
    r = await client.post("/v1/calibrations", content=json.dumps(body, separators=(",", ":")),
                          headers={"content-type": "application/json"})  # fmt: skip
    assert r.status_code in (200, 422), r.text[:300]
    assert time.perf_counter() - t0 < 2 * SLACK_S


# ------------------------------------------------------------------ oversized bodies


def oversized() -> bytes:
    body = base()
    body["objects"][0]["id"] = "x" * 16
    return json.dumps({**body, "padding": "p" * (MAX_BODY + 10)}).encode()


async def test_oversized_bodies_in_process(client: httpx.AsyncClient) -> None:
    for path in ("/v1/poses", "/v1/calibrations", "/v1/hands/adv-big"):
        method = "PUT" if path.startswith("/v1/hands") else "POST"
        r = await client.request(method, path, content=oversized(),
                                 headers={"content-type": "application/json"})  # fmt: skip
        assert_problem(r, 413, "body", "payload-too-large")

    async def chunks() -> AsyncIterator[bytes]:
        data = oversized()
        for i in range(0, len(data), 65536):
            yield data[i : i + 65536]

    r = await client.post(
        "/v1/poses", content=chunks(), headers={"content-type": "application/json"}
    )
    assert_problem(r, 413, "body", "payload-too-large")
    # the service is unharmed
    assert (await client.post("/v1/poses", json=base())).status_code == 200


@pytest.fixture(scope="module")
def http_server() -> Iterator[str]:
    """The app behind a real uvicorn (h11) server on a free loopback port, in a thread."""
    port = free_port()
    app = create_app(Settings(max_body_bytes=MAX_BODY, workers=1))
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60.0
    while not server.started:
        assert time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.05)
    try:
        yield url
    finally:
        server.should_exit = True
        thread.join(30.0)


def test_oversized_and_streamed_bodies_over_http(http_server: str) -> None:
    with httpx.Client(base_url=http_server, timeout=30.0) as c:
        r = c.post("/v1/poses", content=oversized(), headers={"content-type": "application/json"})
        assert_problem(r, 413, "body", "payload-too-large")

        def chunks() -> Iterator[bytes]:
            data = oversized()
            for i in range(0, len(data), 65536):
                yield data[i : i + 65536]

        r = c.post("/v1/poses", content=chunks(), headers={"content-type": "application/json"})
        assert_problem(r, 413, "body", "payload-too-large")
    with httpx.Client(base_url=http_server, timeout=30.0) as c:
        r = c.post("/v1/poses", content=_raw_literal("NaN")(),
                   headers={"content-type": "application/json"})  # fmt: skip
        assert_problem(r, 400, "body", "invalid-json")
        r = c.post("/v1/poses", json=base())
        assert r.status_code == 200 and r.json()["candidates"]


def test_slow_body_does_not_block_other_requests(http_server: str) -> None:
    """A client dribbling its body holds its own request only; others are answered."""

    async def run() -> None:
        async with httpx.AsyncClient(base_url=http_server, timeout=30.0) as c:
            gate = asyncio.Event()

            async def slow() -> AsyncIterator[bytes]:
                yield b'{"joint_angles": ['
                await gate.wait()
                yield b"]}"

            task = asyncio.create_task(
                c.post("/v1/poses", content=slow(), headers={"content-type": "application/json"})
            )
            await asyncio.sleep(0.2)
            t0 = time.perf_counter()
            assert (await c.get("/healthz")).status_code == 200
            assert time.perf_counter() - t0 < 2.0
            gate.set()
            r = await task
            assert_problem(r, 422, None, None)

    asyncio.run(run())
