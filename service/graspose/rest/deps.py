"""Dependencies of the routes, as ``Annotated`` aliases so tests can override them.

They are ``async def`` although they never wait: FastAPI runs a plain ``def`` dependency in
its thread pool, a thread hop per dependency per request (about a tenth of a memory hit)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from graspose.app.access import API_KEY_HEADER, Cell
from graspose.app.errors import AuthenticationError
from graspose.app.metrics import Metrics
from graspose.app.service import PoseService
from graspose.app.settings import Settings
from graspose.rest.problems import ProblemError
from memory_store import PoseMemory

_KEYS_NOTE = "Needed when the service runs with API keys (GRASPOSE_API_KEYS); names the robot cell."
api_key_header = APIKeyHeader(
    name=API_KEY_HEADER, auto_error=False, scheme_name="ApiKey", description=_KEYS_NOTE
)
bearer_token = HTTPBearer(auto_error=False, scheme_name="Bearer", description=_KEYS_NOTE)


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


async def get_cell(
    request: Request,
    api_key: Annotated[str | None, Security(api_key_header)],
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(bearer_token)],
) -> Cell:
    """The caller's robot cell, from its API key (401 when keys are on and it has none)."""
    service: PoseService = request.app.state.service
    key = api_key if api_key else (bearer.credentials if bearer is not None else None)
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
