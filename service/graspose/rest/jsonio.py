"""JSON in (strict, as the domain parser reads it) and compact JSON out."""

from __future__ import annotations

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
    raw = await request.body()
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


class CompactJSONResponse(JSONResponse):
    """Compact JSON, written by orjson (an answer of 23 candidates, 26 kB: 1.3 ms with the
    standard library, 0.07 ms with orjson).

    The wire functions write a number that is not finite as ``null`` themselves
    (``wire_json``); orjson would do the same with one that slipped through, where the
    standard library raised.
    """

    media_type = "application/json"

    def render(self, content: Any) -> bytes:
        return orjson.dumps(content)
