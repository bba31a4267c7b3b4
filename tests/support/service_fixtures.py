"""Requests for the service tests, built with the grasp simulator on a small hand."""

from __future__ import annotations

import contextlib
import math
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import grpc
import httpx
from graspose_client import AsyncGrpcClient

from graspose.app.settings import Settings
from graspose.core.model import Pose
from graspose.core.simulation.grasp import simulate_grasp
from graspose.grpc.server import attach_to_app
from graspose.rest import create_app
from graspose.wire_json import hand_from_dict, object_from_dict

HAND: dict[str, Any] = {
    "palm": {"start": [-0.05, 0.0], "end": [0.05, 0.0], "width": 0.02},
    "fingers": [
        {
            "name": "left",
            "base": [-0.05, 0.0],
            "base_angle": math.pi / 2,
            "flex": -1,
            "links": [{"length": 0.06, "width": 0.012}, {"length": 0.03, "width": 0.01}],
            "joint_limits": [[-0.5, 1.6], [0.0, 1.6]],
        },
        {
            "name": "right",
            "base": [0.05, 0.0],
            "base_angle": math.pi / 2,
            "flex": 1,
            "links": [{"length": 0.06, "width": 0.012}, {"length": 0.03, "width": 0.01}],
            "joint_limits": [[-0.5, 1.6], [0.0, 1.6]],
        },
    ],
}
SQUARE: dict[str, Any] = {
    "id": "square",
    "vertices": [[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]],
}
WEDGE: dict[str, Any] = {
    "id": "wedge",
    "vertices": [[-0.025, -0.015], [0.025, -0.015], [0.0, 0.025]],
}
POSES = [(0.0, 0.05, 0.3), (0.005, 0.06, -0.2), (-0.004, 0.055, 0.8), (0.002, 0.045, 0.05)]


def pose_request(
    obj: dict[str, Any] = SQUARE,
    pose: tuple[float, float, float] = POSES[0],
    objects: list[dict[str, Any]] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """A ``POST /v1/poses`` body for ``obj`` grasped at ``pose`` by :data:`HAND`."""
    hand = hand_from_dict(HAND)
    grasp = simulate_grasp(hand, object_from_dict(obj), Pose(*pose))
    body: dict[str, Any] = {
        "hand": HAND,
        "objects": objects if objects is not None else [obj],
        "joint_angles": [list(r) for r in grasp.joint_angles],
        "torque_flags": [list(r) for r in grasp.torque_flags],
        "options": {"mode": "memory"},  # the service tests exercise the on-demand memory
    }
    body.update(extra)
    return body


def without_timing(answer: dict[str, Any], *drop: str) -> dict[str, Any]:
    """A pose answer without its solve time (and without the top-level members ``drop``, such
    as ``source``), for comparing two answers to one question."""
    out = {k: v for k, v in answer.items() if k not in drop}
    out["stats"] = {k: v for k, v in answer["stats"].items() if k != "solve_ms"}
    return out


@dataclass
class Stack:
    """One app in process: its REST side over ASGI and its gRPC side on a free port."""

    rest: httpx.AsyncClient
    grpc: AsyncGrpcClient
    app: Any = None


@contextlib.asynccontextmanager
async def rest_in_process(
    settings: Settings | None = None,
) -> AsyncIterator[tuple[Any, httpx.AsyncClient]]:
    """The app (default: embedded store), started, with a REST client over ASGI."""
    app = create_app(settings or Settings())
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
            yield app, client


@contextlib.asynccontextmanager
async def rest_and_grpc() -> AsyncIterator[Stack]:
    """The default app (embedded store), started, with a client for each interface."""
    settings = Settings(grpc_port=0)
    app = create_app(settings)
    attach_to_app(app, settings)
    async with app.router.lifespan_context(app):
        channel = grpc.aio.insecure_channel(f"127.0.0.1:{app.state.grpc_port}")
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as rest:
            yield Stack(rest, AsyncGrpcClient(transport=channel, deadline_s=20.0), app)
        await channel.close()
