"""Pure ASGI middleware: the request body limit and the latency histogram."""

from __future__ import annotations

import time

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from graspose.app.metrics import Metrics
from graspose.rest.jsonio import MESH_MEDIA_TYPES
from graspose.rest.problems import problem_response

_BODY_METHODS = {"POST", "PUT", "PATCH"}


class BodyLimitMiddleware:
    """Reads the whole body (at most ``max_bytes``) before the app runs; more is a 413 problem.

    A body sent with a content type other than JSON is a 415 problem.
    """

    def __init__(self, app: ASGIApp, max_bytes: int, max_object_bytes: int | None = None) -> None:
        self.app = app
        self.max_bytes = max_bytes
        #: ``PUT /v1/objects/{id}`` may carry a mesh file (raw or in base64 JSON): its limit.
        self.max_object_bytes = max(max_bytes, max_object_bytes or max_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in _BODY_METHODS:
            await self.app(scope, receive, send)
            return
        headers = dict(scope["headers"])
        is_object = scope["method"] == "PUT" and str(scope.get("path", "")).startswith(
            "/v1/objects/"
        )
        limit = self.max_object_bytes if is_object else self.max_bytes
        length = headers.get(b"content-length")
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                declared = -1
            if declared > limit:
                await self._too_large(scope, receive, send, limit)
                return
        chunks: list[bytes] = []
        total = 0
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            total += len(chunk)
            if total > limit:
                await self._too_large(scope, receive, send, limit)
                return
            chunks.append(chunk)
            more = message.get("more_body", False)
        body = b"".join(chunks)
        ctype = headers.get(b"content-type", b"").split(b";")[0].strip().lower()
        is_json = ctype == b"application/json" or ctype.endswith(b"+json")
        is_mesh = is_object and ctype.decode("latin-1") in MESH_MEDIA_TYPES
        if body and not (is_json or is_mesh):
            said = "application/json" + (
                ", or a mesh file as model/stl, model/obj, model/ply or application/octet-stream"
                if is_object
                else ""
            )
            response = problem_response(
                "unsupported-media-type",
                f"send the body as {said}",
                field="content-type",
                instance=scope.get("path"),
            )
            await response(scope, receive, send)
            return
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _too_large(self, scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        response = problem_response(
            "payload-too-large",
            f"the request body exceeds the limit of {limit} bytes",
            field="body",
            instance=scope.get("path"),
            headers={"Connection": "close"},
        )
        await response(scope, receive, send)


class MetricsMiddleware:
    """Observes every HTTP request's latency, labelled by route template (not raw path)."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = 500

        async def send_wrapper(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            self.metrics.http_latency.labels(scope["method"], template, str(status)).observe(
                time.perf_counter() - t0
            )
