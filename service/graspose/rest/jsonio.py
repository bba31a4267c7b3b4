"""JSON in (strict, as the domain parser reads it) and compact JSON out."""

from __future__ import annotations

import base64
from typing import Annotated, Any

import orjson
from fastapi import Depends, Request
from fastapi.responses import JSONResponse

from graspose.core.errors import InvalidInputError
from graspose.rest.problems import ProblemError
from graspose.wire_json import json_error_reason, loads_strict


async def json_body(request: Request) -> dict[str, Any]:
    """The body as a JSON object, for the domain parser that every interface shares.

    No schema validates it here: :mod:`graspose.wire_json` and the domain types check every
    field, so REST, gRPC and the CLI answer a bad field with the same ``field`` and message.
    """
    return json_object(await request.body())


def json_object(raw: bytes) -> dict[str, Any]:
    """:func:`json_body` of bytes already read (a route that looks at the bytes first)."""
    if not raw:
        raise InvalidInputError("body", "is required: a JSON object")
    try:
        data = loads_strict(raw)
    except ValueError as exc:  # not JSON, not UTF-8, or a NaN / Infinity literal
        raise ProblemError(
            "invalid-json", f"the body is not valid JSON: {json_error_reason(exc)}", field="body"
        ) from None
    if not isinstance(data, dict):
        raise InvalidInputError("body", "must be a JSON object", type(data).__name__)
    return data


#: A route's JSON body (documented by a schema through ``openapi_extra``, see routes).
JsonBody = Annotated[dict[str, Any], Depends(json_body)]

#: Media types of a mesh file sent as the whole body of ``PUT /v1/objects/{id}``, and the
#: format each one says (None: the ``format`` query parameter must say it).
MESH_MEDIA_TYPES: dict[str, str | None] = {
    "model/stl": "stl",
    "model/x.stl-binary": "stl",
    "model/x.stl-ascii": "stl",
    "application/sla": "stl",
    "model/obj": "obj",
    "model/ply": "ply",
    "application/octet-stream": None,
}


async def object_body(request: Request) -> dict[str, Any]:
    """``PUT /v1/objects/{id}``'s body as the JSON contract's object: a JSON body as it is,
    or a mesh file (a :data:`MESH_MEDIA_TYPES` body) as ``{"mesh": {...}}`` with the query's
    ``format``, ``unit``, ``min_face_probability``, ``loops`` and ``convex``."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype not in MESH_MEDIA_TYPES:
        return await json_body(request)
    raw = await request.body()
    if not raw:
        raise InvalidInputError("body", "is required: the mesh file")
    query = request.query_params
    known = ("format", "unit", "min_face_probability", "loops", "convex")
    unknown = next((k for k in query if k not in known), None)
    if unknown is not None:
        raise InvalidInputError(unknown, "is not a query parameter of a mesh upload")
    request.state.mesh_upload = True  # errors name the body and the query, not mesh.*
    file_format = query.get("format") or MESH_MEDIA_TYPES[ctype]
    if file_format is None:
        raise InvalidInputError("format", f"is required with {ctype}: stl, obj or ply")
    mesh: dict[str, Any] = {"format": file_format, "data": base64.b64encode(raw).decode()}
    if "unit" in query:
        mesh["unit"] = query["unit"]
    out: dict[str, Any] = {"mesh": mesh}
    if "min_face_probability" in query:
        out["min_face_probability"] = _query_number(
            query["min_face_probability"], "min_face_probability"
        )
    section: dict[str, Any] = {}
    if "loops" in query:
        section["loops"] = query["loops"]
    if "convex" in query:
        if query["convex"] not in ("true", "false"):
            raise InvalidInputError("convex", "must be true or false", query["convex"])
        section["convex"] = query["convex"] == "true"
    if section:
        out["section"] = section
    return out


def _query_number(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InvalidInputError(name, "must be a number", text) from None


#: ``PUT /v1/objects/{id}``'s body: JSON, or a mesh file (:func:`object_body`).
ObjectBody = Annotated[dict[str, Any], Depends(object_body)]


class CompactJSONResponse(JSONResponse):
    """Compact JSON, written by orjson (an answer of 23 candidates, 26 kB: 1.3 ms with the
    standard library, 0.07 ms with orjson).

    The wire functions write a number that is not finite as ``null`` themselves
    (``wire_json``); orjson would do the same with one that slipped through, where the
    standard library raised.
    """

    media_type = "application/json"

    def render(self, content: Any) -> bytes:
        return compact_json(content)


def compact_json(content: Any) -> bytes:
    """``content`` as :class:`CompactJSONResponse` writes it (a route that sends bytes it
    made itself, ``POST /v1/poses``, writes them so too)."""
    return orjson.dumps(content)
