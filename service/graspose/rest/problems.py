"""``application/problem+json`` (RFC 9457): every error of the API, translated once, here."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

from graspose.app.errors import (
    NotAvailableError,
    RegistryLimitError,
    ServiceUnavailableError,
    SolverTimeoutError,
    UnknownReferenceError,
)
from graspose.core.errors import GraspSimulationError, InvalidInputError, UnknownResourceError

log = logging.getLogger("graspose.rest")

PROBLEM_JSON = "application/problem+json"
TYPE_PREFIX = "urn:graspose:problem:"

#: status -> (type slug, title) of the problems the API returns.
PROBLEM_TYPES: dict[str, tuple[int, str]] = {
    "invalid-json": (400, "The body is not valid JSON"),
    "unauthorized": (401, "Missing or unknown API key"),
    "not-found": (404, "Not found"),
    "unknown-resource": (404, "Unknown resource"),
    "method-not-allowed": (405, "Method not allowed"),
    "payload-too-large": (413, "Request body too large"),
    "unsupported-media-type": (415, "Unsupported media type"),
    "validation-error": (422, "The request does not match the schema"),
    "invalid-input": (422, "Invalid input"),
    "grasp-simulation": (422, "The grasp cannot be simulated"),
    "internal": (500, "Internal error"),
    "not-implemented": (501, "Not implemented"),
    "service-unavailable": (503, "Service unavailable"),
    "solver-timeout": (504, "The solver did not answer in time"),
    "registry-full": (507, "The registry is full"),
}


class ProblemError(Exception):
    """Raise anywhere in the REST layer to answer with a problem."""

    def __init__(
        self,
        slug: str,
        detail: str,
        *,
        field: str | None = None,
        errors: list[dict[str, str]] | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(detail)
        self.slug = slug
        self.detail = detail
        self.field = field
        self.errors = errors
        self.headers = headers


def problem_body(
    slug: str,
    detail: str,
    *,
    field: str | None = None,
    errors: list[dict[str, str]] | None = None,
    instance: str | None = None,
) -> dict[str, Any]:
    status, title = PROBLEM_TYPES[slug]
    body: dict[str, Any] = {
        "type": TYPE_PREFIX + slug,
        "title": title,
        "status": status,
        "detail": detail,
    }
    if instance is not None:
        body["instance"] = instance
    if field is not None:
        body["field"] = field
    if errors is not None:
        body["errors"] = errors
    return body


def problem_response(
    slug: str,
    detail: str,
    *,
    field: str | None = None,
    errors: list[dict[str, str]] | None = None,
    instance: str | None = None,
    headers: dict[str, str] | None = None,
) -> Response:
    body = problem_body(slug, detail, field=field, errors=errors, instance=instance)
    return Response(
        json.dumps(body, allow_nan=False, default=str).encode(),
        status_code=body["status"],
        media_type=PROBLEM_JSON,
        headers=headers,
    )


def field_path(loc: Sequence[int | str]) -> str:
    """A pydantic location as the contract names fields: ``joint_angles[0][1]``, ``hand.palm``."""
    parts = list(loc)
    if parts and parts[0] in ("body", "path", "query"):
        parts = parts[1:]
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += f".{p}" if out else str(p)
    return out or "body"


def validation_items(exc: RequestValidationError) -> list[dict[str, str]]:
    return [
        {"field": field_path(e.get("loc", ())), "message": str(e.get("msg", "")), "type": e["type"]}
        for e in exc.errors()
    ]


def _instance(request: Request) -> str:
    return request.url.path


async def _on_validation(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)
    errors = exc.errors()
    if any(e.get("type") == "json_invalid" for e in errors):
        e = next(e for e in errors if e.get("type") == "json_invalid")
        reason = (e.get("ctx") or {}).get("error", "JSON decode error")
        return problem_response(
            "invalid-json", f"the body is not valid JSON: {reason}", field="body",
            instance=_instance(request),
        )  # fmt: skip
    items = validation_items(exc)
    first = items[0] if items else {"field": "body", "message": "invalid"}
    detail = f"{first['field']}: {first['message']}"
    if len(items) > 1:
        detail += f" (and {len(items) - 1} more)"
    return problem_response(
        "validation-error", detail, field=first["field"], errors=items, instance=_instance(request)
    )


async def _on_problem(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, ProblemError)
    return problem_response(
        exc.slug, exc.detail, field=exc.field, errors=exc.errors, headers=exc.headers,
        instance=_instance(request),
    )  # fmt: skip


async def _on_invalid_input(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, InvalidInputError)
    return problem_response("invalid-input", str(exc), field=exc.field, instance=_instance(request))


async def _on_unknown(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, UnknownResourceError)
    field = exc.field if isinstance(exc, UnknownReferenceError) else None
    return problem_response("unknown-resource", str(exc), field=field, instance=_instance(request))


async def _on_simulation(request: Request, exc: Exception) -> Response:
    return problem_response("grasp-simulation", str(exc), field="pose", instance=_instance(request))


async def _on_unavailable(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, ServiceUnavailableError)
    headers = None
    if exc.retry_after_s is not None:
        headers = {"Retry-After": str(max(1, round(exc.retry_after_s)))}
    return problem_response(
        "service-unavailable", str(exc), headers=headers, instance=_instance(request)
    )


async def _on_timeout(request: Request, exc: Exception) -> Response:
    return problem_response("solver-timeout", str(exc), instance=_instance(request))


async def _on_not_available(request: Request, exc: Exception) -> Response:
    return problem_response("not-implemented", str(exc), instance=_instance(request))


async def _on_registry_full(request: Request, exc: Exception) -> Response:
    return problem_response("registry-full", str(exc), instance=_instance(request))


_HTTP_SLUGS = {404: "not-found", 405: "method-not-allowed", 413: "payload-too-large",
               415: "unsupported-media-type", 503: "service-unavailable"}  # fmt: skip


async def _on_http(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StarletteHTTPException)
    slug = _HTTP_SLUGS.get(exc.status_code)
    if slug is None:
        slug = "invalid-json" if exc.status_code == 400 else "internal"
    headers = dict(exc.headers) if exc.headers else None
    field = "body" if slug == "invalid-json" else None
    return problem_response(
        slug, str(exc.detail), field=field, headers=headers, instance=_instance(request)
    )


async def _on_unexpected(request: Request, exc: Exception) -> Response:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return problem_response(
        "internal", f"an internal error occurred ({type(exc).__name__})",
        instance=_instance(request),
    )  # fmt: skip


def install_problem_handlers(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _on_validation)
    app.add_exception_handler(ProblemError, _on_problem)
    app.add_exception_handler(InvalidInputError, _on_invalid_input)
    app.add_exception_handler(UnknownResourceError, _on_unknown)
    app.add_exception_handler(GraspSimulationError, _on_simulation)
    app.add_exception_handler(ServiceUnavailableError, _on_unavailable)
    app.add_exception_handler(SolverTimeoutError, _on_timeout)
    app.add_exception_handler(NotAvailableError, _on_not_available)
    app.add_exception_handler(RegistryLimitError, _on_registry_full)
    app.add_exception_handler(StarletteHTTPException, _on_http)
    app.add_exception_handler(Exception, _on_unexpected)
