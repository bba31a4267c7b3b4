"""Dependencies of the routes, as ``Annotated`` aliases so tests can override them.

They are ``async def`` although they never wait: FastAPI runs a plain ``def`` dependency in
its thread pool, a thread hop per dependency per request (about a tenth of a memory hit)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Request

from graspose.app.access import API_KEY_HEADER, Cell, key_from_headers
from graspose.app.errors import AuthenticationError
from graspose.app.metrics import Metrics
from graspose.app.service import PoseService
from graspose.app.settings import Settings
from graspose.rest.problems import ProblemError
from memory_store import PoseMemory

_KEYS_NOTE = "Needed when the service runs with API keys (GRASPOSE_API_KEYS); names the robot cell."
#: The two ways to send a key, as OpenAPI security schemes (``rest.app`` puts them on every
#: ``/v1`` route). :func:`get_cell` reads the headers itself: FastAPI's ``Security``
#: dependencies doing the same cost about 80 µs a request (in process: 190 against 110 µs for
#: a repeated hit).
SECURITY_SCHEMES: dict[str, dict[str, Any]] = {
    "ApiKey": {"type": "apiKey", "description": _KEYS_NOTE, "in": "header", "name": API_KEY_HEADER},
    "Bearer": {"type": "http", "description": _KEYS_NOTE, "scheme": "bearer"},
}


async def get_service(request: Request) -> PoseService:
    service: PoseService = request.app.state.service
    return service


async def get_store(request: Request) -> PoseMemory:
    store: PoseMemory = request.app.state.service.store
    return store


async def get_metrics(request: Request) -> Metrics:
    metrics: Metrics = request.app.state.metrics
    return metrics


async def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


async def get_cell(request: Request) -> Cell:
    """The caller's robot cell, from its API key (401 when keys are on and it has none): the
    ``X-API-Key`` header, else ``Authorization: Bearer <key>``, read as gRPC reads its
    metadata (:func:`~graspose.app.access.key_from_headers`)."""
    service: PoseService = request.app.state.service
    key = key_from_headers(request.headers.items())
    try:
        return service.access.authenticate(key)
    except AuthenticationError as exc:
        raise ProblemError(
            "unauthorized",
            f"{exc}: send it as {API_KEY_HEADER} or Authorization: Bearer",
            field=API_KEY_HEADER,
            headers={"WWW-Authenticate": 'Bearer realm="graspose"'},
        ) from None


ServiceDep = Annotated[PoseService, Depends(get_service)]
StoreDep = Annotated[PoseMemory, Depends(get_store)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
CellDep = Annotated[Cell, Depends(get_cell)]
