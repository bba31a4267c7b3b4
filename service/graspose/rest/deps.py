"""Dependencies of the routes, as ``Annotated`` aliases so tests can override them."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from graspose.app.metrics import Metrics
from graspose.app.service import PoseService
from graspose.app.settings import Settings
from memory_store import PoseMemory


def get_service(request: Request) -> PoseService:
    service: PoseService = request.app.state.service
    return service


def get_store(request: Request) -> PoseMemory:
    store: PoseMemory = request.app.state.service.store
    return store


def get_metrics(request: Request) -> Metrics:
    metrics: Metrics = request.app.state.metrics
    return metrics


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


ServiceDep = Annotated[PoseService, Depends(get_service)]
StoreDep = Annotated[PoseMemory, Depends(get_store)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
