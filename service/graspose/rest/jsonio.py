"""Strict JSON in (no NaN / Infinity literals), compact JSON out."""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException

_UNSET = object()


class NonFiniteJSONError(HTTPException):
    """A JSON ``NaN`` / ``Infinity`` literal: not a number the contract allows."""

    def __init__(self, literal: str) -> None:
        super().__init__(
            400, f"the body is not valid JSON: non-finite number literal {literal} is not allowed"
        )


def _reject_constant(literal: str) -> Any:
    raise NonFiniteJSONError(literal)


def loads_strict(body: bytes | str) -> Any:
    """``json.loads`` that refuses the ``NaN``, ``Infinity`` and ``-Infinity`` literals."""
    return json.loads(body, parse_constant=_reject_constant)


class StrictJSONRequest(Request):
    """A request whose ``json()`` rejects non-finite literals (Starlette's accepts them)."""

    async def json(self) -> Any:
        cached = getattr(self, "_strict_json", _UNSET)
        if cached is _UNSET:
            cached = loads_strict(await self.body())
            self._strict_json = cached
        return cached


class StrictJSONRoute(APIRoute):
    """Routes that parse bodies with :class:`StrictJSONRequest`."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def strict_handler(request: Request) -> Response:
            return await handler(StrictJSONRequest(request.scope, request.receive))

        return strict_handler


class CompactJSONResponse(JSONResponse):
    """JSON without spaces; non-finite numbers are a server bug, not silently emitted."""

    media_type = "application/json"

    def render(self, content: Any) -> bytes:
        return json.dumps(content, separators=(",", ":"), allow_nan=False).encode()
